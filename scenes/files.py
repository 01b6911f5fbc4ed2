"""Scenes as TOML files: `python main.py run --scene my_scene.toml`, and every `scenes/*.toml`
is a built-in scene listed with the modules.

    name = "ring"                      # optional: the file's stem
    summary = "a stone ring struck on its side"
    anchor_below = 0.05                # m, optional
    settle_time = 0.1                  # s, optional
    click_speed = 15.0                 # m/s, optional

    [mesh]                             # required
    file = "../assets/ring.obj"        # relative to this file; any format trimesh reads
    size = 2.0                         # largest side after placing, m (default 2)
    elements = 3000                    # or: spacing = 0.08 (m)

    [camera]                           # optional: eye, target (m), fov (degrees)
    [material] [solver] [crush] [dust] [control]
                                       # any field of MaterialConfig, SolverConfig (capacities
                                       # included), CrushConfig, DustConfig, ControlConfig;
                                       # control.map is relative to this file
    [[projectiles]]                    # any number: position, velocity, radius, density, time

Every key is checked: an unknown key, a wrong type or a bad value stops with one sentence
that names the file and the key.
"""
import dataclasses
import functools
import os
import tomllib

import numpy as np

from scenes.asset import SIZE, load_mesh, place
from scenes.base import Scene
from ti_sim.cache import CACHE_DIR, cached
from ti_sim.config import (ConfigError, ControlConfig, CrushConfig, DustConfig, MaterialConfig,
                           Projectile, SolverConfig)

SECTIONS = {"material": MaterialConfig, "solver": SolverConfig, "crush": CrushConfig,
            "dust": DustConfig, "control": ControlConfig}
TOP_KEYS = {"name": str, "summary": str, "anchor_below": float, "settle_time": float,
            "click_speed": float}
MESH_KEYS = {"file": str, "size": float, "elements": int, "spacing": float}
CAMERA_KEYS = {"eye": list, "target": list, "fov": float}
KNOWN = sorted(set(TOP_KEYS) | set(SECTIONS) | {"mesh", "camera", "projectiles"})


def _check_keys(where, section, table, known):
    if not isinstance(table, dict):
        raise ConfigError(f"{where}: {section} must be a table ([{section}]), got {table!r}.")
    for key in table:
        if key not in known:
            name = f"{section}.{key}" if section else key
            raise ConfigError(f"{where}: unknown key {name!r}; known keys there: "
                              f"{', '.join(sorted(known))}.")


def _typed(where, name, value, kind):
    ok = isinstance(value, kind) and not (kind in (int, float) and isinstance(value, bool))
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        return float(value)
    if not ok:
        raise ConfigError(f"{where}: {name} must be {_kind_name(kind)}, got {value!r}.")
    return value


def _kind_name(kind):
    return {str: "a string", float: "a number", int: "an integer", list: "a list of numbers"}[kind]


def _build(where, section, cls, table):
    """A config dataclass from a TOML table, lists turned into tuples; one-sentence errors."""
    fields = {f.name: f for f in dataclasses.fields(cls)}
    _check_keys(where, section, table, fields)
    values = {k: tuple(v) if isinstance(v, list) else v for k, v in table.items()}
    try:
        return cls(**values)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: a value in [{section}] has the wrong type; "
                          f"check {', '.join(sorted(table))}.") from None


def load_scene_file(path: str) -> Scene:
    where = f"scene file {path!r}"
    if not os.path.isfile(path):
        raise ConfigError(f"{where} does not exist.")
    try:
        with open(path, "rb") as f:
            doc = tomllib.load(f)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{where} is not valid TOML ({err}).") from None
    _check_keys(where, "", doc, KNOWN)
    folder = os.path.dirname(os.path.abspath(path))
    top = {k: _typed(where, k, doc[k], kind) for k, kind in TOP_KEYS.items() if k in doc}

    if "mesh" not in doc:
        raise ConfigError(f"{where}: the [mesh] table with its file is required.")
    mesh_doc = doc["mesh"]
    _check_keys(where, "mesh", mesh_doc, MESH_KEYS)
    mesh_doc = {k: _typed(where, f"mesh.{k}", v, MESH_KEYS[k]) for k, v in mesh_doc.items()}
    if "file" not in mesh_doc:
        raise ConfigError(f"{where}: mesh.file is required (a mesh trimesh reads).")
    mesh_path, mesh_size = os.path.join(folder, mesh_doc["file"]), mesh_doc.get("size", SIZE)
    try:
        volume, (lo, hi) = placed_extent(mesh_path, mesh_size)
    except ConfigError as err:
        raise ConfigError(f"{where}: {err}") from None
    if "spacing" in mesh_doc:
        spacing = mesh_doc["spacing"]
    else:
        spacing = float(np.cbrt(volume / mesh_doc.get("elements", 3000)))
    if not spacing > 0:
        raise ConfigError(f"{where}: mesh.spacing must be positive, got {spacing!r}.")

    configs = {}
    for section, cls in SECTIONS.items():
        table = dict(doc.get(section, {}))
        if section == "control" and isinstance(table.get("map"), str):
            table["map"] = os.path.join(folder, table["map"])
        configs[section] = _build(where, section, cls, table)
    throws = doc.get("projectiles", [])
    if not isinstance(throws, list):
        raise ConfigError(f"{where}: projectiles must be an array of tables ([[projectiles]]).")
    projectiles = tuple(_build(where, "projectiles", Projectile, t) for t in throws)

    camera = doc.get("camera", {})
    _check_keys(where, "camera", camera, CAMERA_KEYS)
    centre = 0.5 * (lo + hi)
    size = float((hi - lo).max())
    eye = camera.get("eye", [centre[0] + 1.4 * size, hi[1] * 0.8 + 0.6 * size, lo[2] - 2.2 * size])
    target = camera.get("target", list(centre))
    for key, vec in (("camera.eye", eye), ("camera.target", target)):
        if not (isinstance(vec, list) and len(vec) == 3
                and all(isinstance(c, (int, float)) and not isinstance(c, bool) for c in vec)):
            raise ConfigError(f"{where}: {key} must be three numbers, got {vec!r}.")
    fov = _typed(where, "camera.fov", camera.get("fov", 45.0), float)

    name = top.pop("name", os.path.splitext(os.path.basename(path))[0])
    return Scene(name=name, summary=top.pop("summary", f"scene file {os.path.basename(path)}"),
                 mesh=functools.partial(_placed_copy, mesh_path, mesh_size), spacing=float(spacing),
                 projectiles=projectiles,
                 camera_eye=tuple(map(float, eye)), camera_target=tuple(map(float, target)),
                 camera_fov=fov, **configs, **top)


@functools.lru_cache(maxsize=8)
def _placed(path: str, size: float):
    return place(load_mesh(path), size)


def _placed_copy(path: str, size: float):
    """A scene's mesh: the one in `path` placed with its largest side `size` m, a copy (callers
    may move it)."""
    return _placed(path, size).copy()


def placed_extent(path: str, size: float):
    """(volume m^3, (lo, hi) bounds m) of the placed mesh, kept in the cache by the file's
    bytes, so that loading the scene reads no mesh (scenes/__init__.py says why). ConfigError
    as load_mesh's."""
    try:
        with open(path, "rb") as handle:
            key = ("placed mesh extent", 1, handle.read(), float(size))
    except OSError:
        key = None  # not cached: load_mesh names what is wrong with the path

    def measure():
        mesh = _placed(path, size)
        return {"volume": np.array(mesh.volume), "bounds": np.asarray(mesh.bounds, np.float64)}
    extent = cached(None if key is None else os.path.join(CACHE_DIR, "meshes"), key, measure)
    return float(extent["volume"]), extent["bounds"]
