"""What a scene is: a description (geometry, material, projectiles, camera), never fields.

A scene module builds a `Scene`; `ti_sim.build` turns it into a World and render pieces.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Callable

import numpy as np

from ti_render.config import Lighting
from ti_sim.config import (ControlConfig, CrushConfig, DustConfig, MaterialConfig, Projectile,
                           SolverConfig)

if TYPE_CHECKING:  # the annotation only: a scene's mesh is made when a World is built
    import trimesh

FRAGMENT_ROLLING_FRICTION = 0.35
"""material.rolling_friction of the scenes' objects: how well a Voronoi cell of the jittered
packing rests on a slope by its faces, the tangent of the tilt at which it tips over (the
distance from the foot of its centroid to the nearest edge of the face it stands on, over its
height above that face), the median over 400 cells' faces weighted by face area: 0.36 on
`wall`, 0.40 on `pillar` (quartiles 0.15-0.71). Ai et al. (2011) define mu_r as that tangent.
Without it the scenes' loose elements roll away on the ground or spin in place (40-95 rad/s) for
ever. At the default step it changes the fracture within the chaos floor: on the wall, five
0.1 mm nudges of the ball each run at the default step and at dt/8 differed pairwise by a
broken-bond curve L1 of 0.149 and fragment sizes of 0.108 decades (mean), against 0.135 and
0.183 between the reference's own nudges (0.084 and 0.070 pairwise at 0)."""


@dataclass(frozen=True)
class Scene:
    name: str
    summary: str
    """One line for `main.py scenes`."""
    mesh: Callable[[], trimesh.Trimesh]
    """Builds the object's watertight mesh in world coordinates (m, y up, ground at y = 0)."""
    spacing: float
    """Element spacing of the jittered packing, m (about the element diameter)."""
    material: MaterialConfig = field(default_factory=MaterialConfig)
    solver: SolverConfig = field(default_factory=SolverConfig)
    crush: CrushConfig = field(default_factory=CrushConfig)
    """Crushing into debris and dust; off unless the scene turns it on."""
    dust: DustConfig = field(default_factory=DustConfig)
    control: ControlConfig = field(default_factory=ControlConfig)
    """Brittleness map and strength hierarchy; off ('none') unless the scene sets them."""
    projectiles: tuple = ()
    """Projectile throws with their times."""
    settle_time: float = 0.0
    """Seconds of damped settling under gravity before t = 0 (cached), so a standing object
    starts in static equilibrium; 0 starts from the unstressed packing."""
    anchor_below: float | None = None
    """Elements whose centre lies below this height (m) are anchored to the ground."""
    lighting: Lighting = field(default_factory=Lighting)
    camera_eye: tuple = (6.0, 3.0, -7.0)
    camera_target: tuple = (0.0, 1.0, 0.0)
    camera_fov: float = 45.0
    surface_color: tuple = (0.72, 0.36, 0.25)
    crack_color: tuple = (0.85, 0.78, 0.68)
    click_projectile: Projectile = Projectile(position=(0, 0, 0), velocity=(0, 0, 0), radius=0.15)
    """Size and density of balls thrown by clicking (position and velocity are set then)."""
    click_speed: float = 15.0
    """Speed of a clicked ball, m/s."""

    def anchored(self, positions: np.ndarray) -> np.ndarray:
        if self.anchor_below is None:
            return np.zeros(len(positions), bool)
        return positions[:, 1] < self.anchor_below
