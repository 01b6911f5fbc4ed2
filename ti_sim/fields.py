"""Taichi fields of an object to numpy and back in one kernel launch each way: the snapshots
that timelines and caches keep, the uploads at build, the host reads of the state.

Taichi's own `to_numpy` / `from_numpy` compile one copy kernel per field and direction (about
50 ms each on a CPU, in every process: the offline cache keys on the field's identity), so
a World paid several seconds of compilation for its uploads and its first snapshot. Here a
set of fields travels through one flat 32-bit buffer, float32 bit-cast so that the copy is
exact, and each set compiles one kernel per direction, a single loop over all its entries.
"""
import mmap

import numpy as np
import taichi as ti
from taichi.lang.field import Field
from taichi.lang.matrix import MatrixField

WORD = {ti.f32: np.float32, ti.i32: np.int32}
"""The dtypes a packed field may have (32-bit: one word per component); its entries are
scalars or vectors."""


def fields_of(obj) -> dict:
    """Every Taichi field among obj's attributes, by attribute name."""
    return {name: value for name, value in vars(obj).items() if isinstance(value, Field)}


def element_shape(f) -> tuple:
    """The shape of one entry of f in numpy: () for scalars, (n,) vectors, (n, m) matrices."""
    if isinstance(f, MatrixField):
        return (f.n,) if f.ndim == 1 else (f.n, f.m)
    return ()


def _count(shape) -> int:
    return int(np.prod(shape, dtype=np.int64))


class _Layout:
    """A set of fields in the flat buffer, in name order: field k's words start at
    offsets[k], and its entries are iterations firsts[k]:firsts[k + 1] of the copy loop."""

    def __init__(self, fields: dict):
        self.names = tuple(sorted(fields))
        self.fields = tuple(fields[name] for name in self.names)
        for name, f in zip(self.names, self.fields):
            if f.dtype not in WORD or (isinstance(f, MatrixField) and f.ndim != 1):
                raise TypeError(f"field {name} ({f.dtype}, {element_shape(f)} per entry) cannot be packed: "
                                "only f32 and i32 scalar and vector fields can")
        self.shapes = tuple(tuple(f.shape) + element_shape(f) for f in self.fields)
        self.sizes = tuple(_count(element_shape(f)) for f in self.fields)
        """words per entry"""
        self.offsets = tuple(int(x) for x in np.cumsum([0] + [_count(s) for s in self.shapes]))
        # per field, fixed while its fields are: the entries, the entries of one row, and the
        # dtype and slice of its words (a snapshot splits a buffer of ~200 fields every frame)
        self.entries = tuple(_count(f.shape) for f in self.fields)
        self.row_entries = tuple(_count(f.shape[1:]) for f in self.fields)
        self.views = tuple((name, WORD[f.dtype], slice(start, start + _count(shape)), shape)
                           for name, f, shape, start in zip(self.names, self.fields, self.shapes, self.offsets))
        self.firsts = self.firsts_of({})

    def firsts_of(self, used: dict) -> np.ndarray:
        """Where each field's entries start in the copy loop when the fields named in `used`
        copy only their first used[name] rows (the others all of theirs), and its end."""
        entries = [n if name not in used else max(0, min(int(used[name]), f.shape[0])) * row
                   for name, f, n, row in zip(self.names, self.fields, self.entries, self.row_entries)]
        return np.cumsum([0] + entries).astype(np.int32)

    def split(self, buffer: np.ndarray) -> dict:
        """Each field's array, a view into `buffer`."""
        return {name: buffer[words].view(dtype).reshape(shape) for name, dtype, words, shape in self.views}

    def join(self, arrays: dict) -> np.ndarray:
        buffer = np.empty(self.offsets[-1], np.int32)
        for name, f, shape, start in zip(self.names, self.fields, self.shapes, self.offsets):
            array = np.asarray(arrays[name], WORD[f.dtype])
            if array.shape != shape:
                raise ValueError(f"{name}: an array of shape {array.shape} for a field of shape {shape}")
            buffer[start:start + array.size] = array.reshape(-1).view(np.int32)
        return buffer


@ti.func
def _entry_index(flat, shape: ti.template()):
    """The field index of the flat-th entry, row-major."""
    index = ti.Vector.zero(ti.i32, ti.static(len(shape)))
    rest = flat
    for d in ti.static(range(len(shape) - 1, -1, -1)):
        index[d] = rest % shape[d]
        rest //= shape[d]
    return index


@ti.func
def _copy_entry(entry: ti.template(), f: ti.template(), at, words: ti.template(), pack: ti.template()):
    """One field entry to words[at:at + size] (pack) or back (written out without helper
    functions: Taichi's front end parses a function again at every call, and it runs for
    every kernel of every process, cached or not)."""
    if ti.static(not isinstance(f, MatrixField)):
        if ti.static(pack):
            words[at] = ti.bit_cast(entry, ti.i32) if ti.static(f.dtype == ti.f32) else entry
        else:
            entry = ti.bit_cast(words[at], ti.f32) if ti.static(f.dtype == ti.f32) else words[at]
    else:
        for c in ti.static(range(f.n)):
            if ti.static(pack):
                words[at + c] = ti.bit_cast(entry[c], ti.i32) if ti.static(f.dtype == ti.f32) else entry[c]
            else:
                entry[c] = ti.bit_cast(words[at + c], ti.f32) if ti.static(f.dtype == ti.f32) else words[at + c]


@ti.func
def _copy(e, lo: ti.template(), hi: ti.template(), layout: ti.template(), words: ti.template(),
          firsts: ti.template(), pack: ti.template()):
    """Loop iteration e, which lies in one of the fields lo..hi-1 (field k's copied entries
    are iterations firsts[k]:firsts[k + 1], a run-time array: a pool copies only its used
    rows): a binary search over the fields that unrolls at compile time. One loop for all
    fields, since a loop per field is a task per field and compiles 4x slower (2.6 s against
    0.6 s for a World's state). Each iteration copies one entry: a loop over the longest
    field testing `e < n_k` for every field lost the writes past the first field's length to
    Taichi 1.7.4's optimiser."""
    if ti.static(hi - lo > 1):
        mid = ti.static((lo + hi) // 2)
        if e < firsts[mid]:
            _copy(e, lo, mid, layout, words, firsts, pack)
        else:
            _copy(e, mid, hi, layout, words, firsts, pack)
    else:
        f = ti.static(layout.fields[lo])
        j = e - firsts[lo]
        at = layout.offsets[lo] + j * layout.sizes[lo]
        if ti.static(len(f.shape) == 0):
            _copy_entry(f[None], f, at, words, pack)
        else:
            _copy_entry(f[_entry_index(j, f.shape)], f, at, words, pack)


@ti.kernel
def _pack(layout: ti.template(), words: ti.types.ndarray(dtype=ti.i32, ndim=1),
          firsts: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    for e in range(firsts[ti.static(len(layout.fields))]):
        _copy(e, 0, ti.static(len(layout.fields)), layout, words, firsts, True)


@ti.kernel
def _unpack(layout: ti.template(), words: ti.types.ndarray(dtype=ti.i32, ndim=1),
            firsts: ti.types.ndarray(dtype=ti.i32, ndim=1)):
    for e in range(firsts[ti.static(len(layout.fields))]):
        _copy(e, 0, ti.static(len(layout.fields)), layout, words, firsts, False)


def _layout_of(obj, names=None) -> _Layout:
    """The layout of obj's fields (or of those named), kept on obj while its fields stay the
    same objects: one kernel per set."""
    fields = fields_of(obj)
    chosen = {name: fields[name] for name in (names if names is not None else fields)}
    key = tuple(sorted((name, id(f)) for name, f in chosen.items()))
    layouts = obj.__dict__.setdefault("_field_layouts", {})
    if key not in layouts:
        layouts[key] = _Layout(chosen)
    return layouts[key]


HUGE_PAGES_FROM = 4 << 20
"""Bytes from which read_fields' buffer is asked for in huge pages (Linux, where transparent
huge pages are given on request): a timeline keeps every frame's snapshot, so each lands in
memory never touched before, and faulting it in 4 KiB pages cost more than the copy itself
(the wall's snapshot: 35 ms a frame when kept, 10-12 ms when its memory was reused)."""


def _fresh_words(n: int) -> np.ndarray:
    """An uninitialised int32 array of n words for read_fields to fill."""
    if n * 4 < HUGE_PAGES_FROM or not hasattr(mmap, "MADV_HUGEPAGE"):
        return np.empty(n, np.int32)
    memory = mmap.mmap(-1, n * 4)
    try:
        memory.madvise(mmap.MADV_HUGEPAGE)
    except OSError:  # a kernel without transparent huge pages: small pages, as np.empty
        pass
    return np.frombuffer(memory, np.int32, n)


def read_fields(obj, used: dict | None = None, names=None) -> dict:
    """numpy copies of obj's fields (or of those named), views into one fresh buffer; `used`
    {name: n} copies only the first n rows of a pool (the rows past n are never read before
    they are written), and copies them out of the buffer, so a timeline that keeps them does
    not keep the pool's room. A frame's snapshot of the wall after its impact went from 17.8
    to 12.6 ms: its debris pool has room for 200,000 pieces and held 5,776, its break log
    room for 65,536 bonds and held about 4,500."""
    layout = _layout_of(obj, names)
    words = _fresh_words(layout.offsets[-1])
    used = used or {}
    _pack(layout, words, layout.firsts if not used else layout.firsts_of(used))
    out = layout.split(words)
    for name, n in used.items():
        out[name] = out[name][:max(n, 0)].copy()
    return out


def write_fields(obj, arrays: dict, names=None):
    """Back to `read_fields(obj)` (a pool cut to its first rows gets zeros after them); with
    `names`, only those fields (an upload of what a build computed)."""
    layout = _layout_of(obj, names)
    full = {}
    for name, f in zip(layout.names, layout.fields):
        array = np.asarray(arrays[name])
        if f.shape and array.ndim and array.shape[0] < f.shape[0]:
            padded = np.zeros((f.shape[0],) + array.shape[1:], array.dtype)
            padded[:array.shape[0]] = array
            array = padded
        full[name] = array
    _unpack(layout, layout.join(full), layout.firsts)


class HostValues:
    """Fields of `owner` that the host sets (settings, run-time parameters), mirrored here
    and uploaded together in one kernel launch on every `set` once each has a value (so a
    build's setters upload once, at the end): a Python-scope write to a field compiles an
    accessor kernel for it, 50-130 ms per field in every process."""

    def __init__(self, owner, names):
        self.owner, self.names, self.values = owner, tuple(names), {}

    def set(self, **values):
        unknown = set(values) - set(self.names)
        if unknown:
            raise KeyError(f"not among the host-set fields: {sorted(unknown)}")
        self.values.update(values)
        if len(self.values) == len(self.names):
            write_fields(self.owner, self.values, names=self.names)
