"""Taichi fields of an object to numpy and back: the snapshots that timelines and caches keep."""
import numpy as np
from taichi.lang.field import Field
from taichi.lang.matrix import MatrixField
from taichi.lang.util import to_numpy_type


def fields_of(obj) -> dict:
    """Every Taichi field among obj's attributes, by attribute name."""
    return {name: value for name, value in vars(obj).items() if isinstance(value, Field)}


def element_shape(f) -> tuple:
    """The shape of one entry of f in numpy: () for scalars, (n,) vectors, (n, m) matrices."""
    if isinstance(f, MatrixField):
        return (f.n,) if f.ndim == 1 else (f.n, f.m)
    return ()


def read_fields(obj, used: dict | None = None) -> dict:
    """numpy copies of obj's fields; `used` {name: n} keeps only the first n rows of a pool
    (the rows past n are never read before they are written; an empty pool is not read)."""
    used = used or {}
    out = {}
    for name, f in fields_of(obj).items():
        if name not in used:
            out[name] = f.to_numpy()
        elif used[name] > 0:
            out[name] = f.to_numpy()[:used[name]]
        else:
            out[name] = np.zeros((0,) + element_shape(f), to_numpy_type(f.dtype))
    return out


def write_fields(obj, arrays: dict):
    """Back to `read_fields(obj)`; a pool cut to its first rows gets zeros after them."""
    for name, f in fields_of(obj).items():
        array = arrays[name]
        if f.shape and array.shape[0] < f.shape[0]:
            full = np.zeros((f.shape[0],) + array.shape[1:], array.dtype)
            full[:array.shape[0]] = array
            array = full
        f.from_numpy(array)
