"""Small bodies with closed-form geometry for physics tests (regular lattices of cubes), and
a scene shortened for the slow backend."""
import dataclasses
from types import SimpleNamespace

import numpy as np

from ti_sim.packing import loose_spheres as spheres  # noqa: F401  (unbonded elements of one radius)


def lattice(shape, spacing, origin=(0.0, 0.0, 0.0)):
    """Cubic cells of edge `spacing` on a (nx, ny, nz) grid, bonded face to face: face area
    spacing^2, polar moment of a square spacing^4 / 6, volume spacing^3."""
    nx, ny, nz = shape
    idx = np.arange(nx * ny * nz).reshape(shape)
    grid = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1)
    pos = (grid.reshape(-1, 3) * spacing + np.asarray(origin)).astype(np.float32)
    pairs = []
    for axis in range(3):
        a = np.take(idx, range(shape[axis] - 1), axis=axis).ravel()
        b = np.take(idx, range(1, shape[axis]), axis=axis).ravel()
        pairs.append(np.stack([a, b], 1))
    bonds = np.concatenate(pairs).astype(np.int32)
    bonds = bonds[np.lexsort((bonds[:, 1], bonds[:, 0]))]
    nb = len(bonds)
    return SimpleNamespace(
        positions=pos, radii=np.full(len(pos), 0.5 * spacing, np.float32),
        volumes=np.full(len(pos), spacing ** 3), bonds=bonds,
        bond_area=np.full(nb, spacing ** 2, np.float32),
        bond_centroid=(0.5 * (pos[bonds[:, 0]] + pos[bonds[:, 1]])).astype(np.float32),
        bond_polar_moment=np.full(nb, spacing ** 4 / 6.0, np.float32))


STRUCK_FRAME = 1.0 / 240.0
"""s: a frame of pillar_struck_at_once (37 substeps); the first crushes elements into debris and dust."""


def pillar_struck_at_once():
    """The `pillar` scene with its ball 5 cm from the column at t = 0 instead of 0.65 m away at
    0.02 s: it crushes within the first STRUCK_FRAME, where the scene's own ball needs ~280
    substeps to (a minute on Mesa's software Vulkan)."""
    from scenes import get_scene
    scene = get_scene("pillar")
    ball = dataclasses.replace(scene.projectiles[0], position=(0.0, 1.2, -0.6), time=0.0)
    return dataclasses.replace(scene, projectiles=(ball,))
