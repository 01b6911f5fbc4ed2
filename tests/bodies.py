"""Small bodies with closed-form geometry for physics tests (ti_sim.packing's lattice of
bonded cubes and loose spheres, re-exported), and a scene shortened for the slow backend."""
import dataclasses

from ti_sim.packing import lattice  # noqa: F401  (bonded cubes on a grid)
from ti_sim.packing import loose_spheres as spheres  # noqa: F401  (unbonded elements of one radius)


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
