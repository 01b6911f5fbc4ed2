"""A scene from the user's own mesh (`--mesh FILE [--map IMAGE] [--map-axis z] [--elements N]`).

The mesh is anything trimesh reads. It is repaired when it is not watertight (vertices merged,
holes filled, normals made consistent) or refused with one sentence. Its largest side is
scaled to SIZE metres, it is centred over the origin on the ground, packed with about N
elements, anchored where it touches the ground, and a steel ball is aimed at its centre from
the camera's side. With a map, the strengths follow it through the hierarchy.
"""
import os

import numpy as np

from scenes.base import FRAGMENT_ROLLING_FRICTION, Scene
from ti_sim.config import ConfigError, ControlConfig, MaterialConfig, Projectile

SIZE = 2.0
"""Largest side of the placed object, m."""
DEFAULT_ELEMENTS = 3000
MAX_ELEMENTS = 200_000


def load_mesh(path: str):
    """The mesh in `path`, watertight (repaired if needed); ConfigError when it cannot be."""
    import trimesh
    if not os.path.isfile(path):
        raise ConfigError(f"--mesh {path!r} does not exist.")
    try:
        mesh = trimesh.load(path, force="mesh", process=True)
    except Exception:  # trimesh raises many types for unreadable files
        raise ConfigError(f"--mesh {path!r} is not a mesh trimesh can read (OBJ, STL, PLY, "
                          "GLB, OFF, ...).") from None
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ConfigError(f"--mesh {path!r} holds no triangles.")
    if not mesh.is_watertight:
        mesh.merge_vertices()   # duplicated vertices (STL) are the common cause
    for repair in (trimesh.repair.fill_holes, trimesh.repair.fix_normals):
        if not mesh.is_watertight:
            try:
                repair(mesh)
            except ImportError:   # some repairs need networkx, which is optional
                pass
    if not mesh.is_watertight:
        open_edges = int(len(trimesh.grouping.group_rows(mesh.edges_sorted, require_count=1)))
        raise ConfigError(f"--mesh {path!r} is not watertight ({open_edges} open edges) and "
                          "could not be repaired; close its holes in a modeller and try again.")
    if mesh.volume < 0:
        mesh.invert()
    return mesh


def place(mesh, size: float = SIZE):
    """Scaled so its largest side is `size`, centred over the origin, standing on y = 0."""
    mesh = mesh.copy()
    extent = float(np.ptp(mesh.bounds, axis=0).max())
    mesh.apply_scale(size / extent)
    lo, hi = mesh.bounds
    mesh.apply_translation((-(lo[0] + hi[0]) / 2, -lo[1], -(lo[2] + hi[2]) / 2))
    return mesh


def asset_scene(mesh_path: str, map_path: str | None = None, map_axis: str = "z",
                elements: int = DEFAULT_ELEMENTS) -> Scene:
    if not 50 <= elements <= MAX_ELEMENTS:
        raise ConfigError(f"--elements must lie in [50, {MAX_ELEMENTS}], got {elements}.")
    placed = place(load_mesh(mesh_path))
    spacing = float(np.cbrt(placed.volume / elements))
    lo, hi = placed.bounds
    centre = 0.5 * (lo + hi)
    height = float(hi[1])
    control = ControlConfig()
    if map_path is not None:
        control = ControlConfig(mode="hierarchy", map=map_path, map_axis=map_axis)
    distance = 1.2 * SIZE
    ball = Projectile(position=(float(centre[0]), float(centre[1]), float(lo[2] - distance)),
                      velocity=(0.0, 0.0, 10.0), radius=0.08 * SIZE, time=0.05)
    name = os.path.splitext(os.path.basename(mesh_path))[0]
    return Scene(
        name=name,
        summary=f"your mesh {os.path.basename(mesh_path)}, {SIZE:g} m across, ~{elements} elements",
        mesh=placed.copy,
        spacing=spacing,
        material=MaterialConfig(tensile_strain_limit=2.0e-3, shear_strain_limit=8.0e-3,
                                bending_angle_limit=0.04, twist_angle_limit=0.05,
                                rolling_friction=FRAGMENT_ROLLING_FRICTION),
        control=control,
        projectiles=(ball,),
        anchor_below=0.6 * spacing,
        settle_time=0.1,
        camera_eye=(float(centre[0] + 1.4 * SIZE), float(height * 0.8 + 0.6 * SIZE),
                    float(lo[2] - 2.2 * SIZE)),
        camera_target=(float(centre[0]), float(centre[1]), float(centre[2])),
    )
