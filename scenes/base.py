"""What a scene is: a description (geometry, material, projectiles, camera), never fields.

A scene module builds a `Scene`; `ti_sim.build` turns it into a World and render pieces.
"""
from dataclasses import dataclass, field
from typing import Callable

import numpy as np
import trimesh

from ti_render.config import Lighting
from ti_sim.config import (ControlConfig, CrushConfig, DustConfig, MaterialConfig, Projectile,
                           SolverConfig)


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
