"""From a scene description to a running World: mesh, cached packing, anchors, fields."""
import os
from dataclasses import dataclass

from .config import ConfigError
from .packing import Packing, PackingError, pack_mesh
from .world import World

CACHE_DIR = os.environ.get("TI_DESTRUCTION_CACHE",
                           os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), ".cache"))
"""Where precomputed packings are kept, keyed by a hash of their inputs."""


@dataclass
class Built:
    scene: object
    packing: Packing
    world: World


def build_packing(scene, seed: int = 0, with_pieces: bool = True, spacing: float | None = None) -> Packing:
    """The scene's packing (cached on disk); a bad mesh raises ConfigError with one sentence."""
    try:
        mesh = scene.mesh()
        return pack_mesh(mesh, spacing or scene.spacing, seed=seed, with_pieces=with_pieces,
                         cache_dir=os.path.join(CACHE_DIR, "packing"))
    except PackingError as err:
        raise ConfigError(f"scene {scene.name!r}: {err}") from None


def build_world(scene, seed: int = 0, with_pieces: bool = True, spacing: float | None = None,
                material=None, solver=None) -> Built:
    """Packing plus World for `scene`; projectiles are thrown later by the scheduler."""
    packing = build_packing(scene, seed, with_pieces, spacing)
    world = World(packing, material or scene.material, solver or scene.solver,
                  kinematic=scene.anchored(packing.positions))
    return Built(scene=scene, packing=packing, world=world)


class ProjectileSchedule:
    """Throws the scene's projectiles at the start of the frame in which their time falls."""

    def __init__(self, projectiles):
        self.pending = sorted(projectiles, key=lambda p: p.time)
        self.next = 0

    def reset(self):
        self.next = 0

    def due(self, world, frame_end: float):
        while self.next < len(self.pending) and self.pending[self.next].time <= frame_end:
            world.throw(self.pending[self.next])
            self.next += 1

