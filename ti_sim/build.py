"""From a scene description to a Simulation: mesh, cached packing, anchors, fields, settling."""
import os

import numpy as np

from .cache import CACHE_DIR, SOLVER_SOURCE, cached
from .config import ConfigError
from .control import plan as plan_control
from .packing import Packing, PackingError, pack_mesh
from .simulation import Simulation
from .world import World



def build_packing(scene, seed: int = 0, with_pieces: bool = True, spacing: float | None = None,
                  mesh=None) -> Packing:
    """The scene's packing (cached on disk); a bad mesh raises ConfigError with one sentence."""
    try:
        mesh = scene.mesh() if mesh is None else mesh
        return pack_mesh(mesh, spacing or scene.spacing, seed=seed, with_pieces=with_pieces,
                         cache_dir=os.path.join(CACHE_DIR, "packing"))
    except PackingError as err:
        raise ConfigError(f"scene {scene.name!r}: {err}") from None


def build_simulation(scene, seed: int = 0, with_pieces: bool = True, spacing: float | None = None,
                     material=None, solver=None) -> Simulation:
    """Packing, World and projectile schedule for `scene`, settled under gravity."""
    mesh = scene.mesh()
    packing = build_packing(scene, seed, with_pieces, spacing, mesh=mesh)
    control = plan_control(scene.control, mesh, packing, spacing or scene.spacing)
    material, solver = material or scene.material, solver or scene.solver
    anchored = scene.anchored(packing.positions)
    dust = dust_grid_for(scene.dust, packing) if scene.dust.enabled else None
    world = World(packing, material, solver, kinematic=anchored, strength_scale=control.scale(),
                  crush=scene.crush, dust=dust, seed=seed)
    if scene.settle_time > 0.0:
        settle_in_place(world, packing, anchored, scene.settle_time)
    return Simulation(world, scene.projectiles, scene=scene, packing=packing, control=control, seed=seed)


def dust_grid_for(config, packing):
    """The dust domain: the object's bounds plus padding, from the ground up to config.height."""
    from .dust import DustGrid
    lo = packing.positions.min(0) - config.padding
    hi = packing.positions.max(0) + config.padding
    lo[1] = 0.0
    hi[1] = max(hi[1], config.height)
    return DustGrid(config, lo, hi, closed=config.room)


SETTLE_VERSION = 3
"""Bumped for a change outside ti_sim/ that alters a settle's bits (3: fast math off on the CPU,
app/backend.py); changes inside it are in SOLVER_SOURCE."""


def settle_in_place(world, packing, anchored, duration):
    """Start from static equilibrium under gravity (World.settle), cached by its inputs."""
    m = world.material
    # critical damping of a wave crossing the object once, which is its slowest elastic mode
    size = float(np.ptp(packing.positions, axis=0).max())
    damping_rate = 2.0 * np.pi * np.sqrt(m.youngs_modulus / m.density) / size
    key = (SETTLE_VERSION, SOLVER_SOURCE, packing.positions, packing.bonds, packing.bond_area, anchored,
           repr(m), repr(world.solver), duration)
    state = cached(os.path.join(CACHE_DIR, "settle"), key,
                   lambda: world.settle(duration, damping_rate))
    world.set_initial(state["u"], state["q"])
