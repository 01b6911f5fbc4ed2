"""The EDEM world of one scene: model, state, neighbour grid, integrator and guards together,
with the host API (reset, throw, advance, settle, stats).

- `model` (ti_sim/model.py): what never changes after build: rest frames, stiffness, limits,
  the stable step bound, the run-time parameters.
- `state` (ti_sim/state.py): what a substep advances: poses, velocities, bonds, projectiles.
- `grid` (ti_sim/neighbors.py): the hash grid and Verlet lists.
- `integrator` (ti_sim/integrator.py; its crushing and debris stages in crush_stages.py): the
  stages of a substep and the megakernel.
- `guards` (ti_sim/guards.py): the NaN and energy checks and the stats reduction.
The renderer and the exporters read `model` and `state` fields; their modules' docstrings give
each field's shape, dtype and unit.
"""
import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from . import bonds as bondlib
from .config import CrushConfig, MaterialConfig, Projectile, SolverConfig
from .debris import DebrisPool
from .fields import fields_of, read_fields, write_fields
from .guards import Guards
from .integrator import Integrator
from .model import Model
from .neighbors import NeighborGrid
from .state import LOG_FIELDS, State

ENERGY_CHECK_SUBSTEPS = 128
"""Substeps between energy checks (at a frame's end): every frame when a frame is a full 1/30 s,
every few when the window simulates a few substeps per frame (a check costs a reduction and a
read, about 2 ms on the wall)."""

DEBRIS_EVERY = 8
"""Debris moves every this many substeps (with that many times dt): points need no elastic
stability limit, only to move less than an element radius per step."""


@dataclass(frozen=True)
class FrameStats:
    """Totals at the end of a frame (read once per frame)."""
    t: float
    elements_alive: int
    bonds_intact: int
    bonds_broken: dict
    kinetic_energy: float
    elastic_energy: float
    gravity_energy: float
    grid_overflow: int
    elements_asleep: int = 0
    elements_crushed: int = 0
    debris_alive: int = 0
    debris_overflow: int = 0
    mass_elements: float = 0.0
    """kg in live elements"""
    mass_debris: float = 0.0
    mass_dust: float = 0.0
    """kg turned into dust by crushing (and pool overflow)"""


@ti.data_oriented
class World:
    """Elements (spheres with pose), pore springs and projectiles of one scene.

    packing: a Packing (positions, radii, volumes, bonds with area/centroid/polar moment).
    kinematic: (N,) bool, elements whose motion is prescribed (anchored when their velocity
    is zero); strength_scale: (B,) per-bond multiplier p of the break limits (1 = none);
    dust: a DustGrid that takes the dust of cracks and crushing, or None."""

    def __init__(self, packing, material: MaterialConfig, solver: SolverConfig,
                 kinematic=None, strength_scale=None, crush: CrushConfig | None = None,
                 dust=None, seed: int = 0):
        self.solver = solver
        self.crush = crush if crush is not None and crush.enabled else None
        self.dust = dust
        self.crushing, self.has_dust = self.crush is not None, dust is not None
        self.sleeping = solver.sleep_speed > 0.0
        self.seed = seed
        self.model = Model(packing, material, solver, kinematic, strength_scale, self.crush)
        m = self.model
        self.state = State(m.n_elements, m.n_bonds, solver, self.sleeping, self.crushing)
        self.grid = NeighborGrid(m, self.state, solver)
        if self.crushing:
            self.debris = DebrisPool(self.crush.debris_capacity)
        pool = self.debris if self.crushing else None
        self.guards = Guards(m, self.state, self.grid, pool)
        self.integrator = Integrator(m, self.state, self.grid, self.guards, crush=self.crush, debris=pool,
                                     dust=dust, seed=seed)
        n = m.n_elements
        self.initial = {"alive": np.ones(n, np.int32), "u": np.zeros((n, 3), np.float32),
                        "v": np.zeros((n, 3), np.float32),
                        "q": np.tile(np.array([1, 0, 0, 0], np.float32), (n, 1)),
                        "w": np.zeros((n, 3), np.float32)}
        """The state `reset` returns to (the settled pose once settled)."""
        self.reset()

    # ------------------------------------------------------------------ the model's figures
    n_elements = property(lambda self: self.model.n_elements)
    n_bonds = property(lambda self: self.model.n_bonds)
    total_mass = property(lambda self: self.model.total_mass, doc="kg")
    dt_limit = property(lambda self: self.model.dt_limit, doc="the stable step bound, s")
    dt_max = property(lambda self: self.model.dt_max, doc="the solver's substep, s")
    min_radius = property(lambda self: self.model.min_radius, doc="m")
    max_radius = property(lambda self: self.model.max_radius, doc="m")
    n_projectiles = property(lambda self: self.state.n_projectiles)
    material = property(lambda self: self.model.material)
    omega_max = property(lambda self: self.model.omega_max, doc="rad/s, the bound's fastest mode")
    gamma_max = property(lambda self: self.model.gamma_max, doc="1/s, the bound's largest damping rate")

    @property
    def time(self) -> float:
        """Simulated time since the reset, s (the caller of a bare `substep` moves it on)."""
        return self.state.time

    @time.setter
    def time(self, value: float):
        self.state.time = value

    @property
    def projectiles_used(self) -> int:
        return self.state.projectiles_used

    # ------------------------------------------------------------------ host API
    def set_parameters(self, **knobs):
        """Run-time knobs (gravity, youngs_modulus, restitution, friction, rolling_friction,
        global_damping): see Model.set_parameters."""
        self.model.set_parameters(**knobs)

    def set_material(self, material: MaterialConfig):
        """Another material (same density) in place, without a recompile: see Model.set_material."""
        self.model.set_material(material)

    def set_strength_scale(self, scale):
        """New per-bond multipliers p of the break limits, (B,) or None for p = 1; no
        recompile (the window's control sliders apply them on reset)."""
        self.model.set_strength_scale(scale)

    def reset(self):
        """Back to the initial state: all bonds intact, no projectiles, t = 0."""
        s = self.state
        write_fields(s, self.initial, names=self.initial)
        self.clear_dynamic()
        s.time = 0.0
        s.projectiles_used = 0
        self.debris_clock = 0.0
        self.guards.energy_budget = None  # J; set after the next substep (see check_energy)
        self.guards.driven = False
        self.substeps_unchecked = 0

    @ti.kernel
    def clear_dynamic(self):
        """The state's bonds, projectiles, energies and counters, the neighbour grid, the
        guards and the debris pool back to empty, in one launch: on the CPU a kernel costs
        about 80 ms to compile however small, and these were four."""
        self.state.clear()
        self.grid.clear()
        self.guards.clear()
        if ti.static(self.crushing):
            self.debris.clear()

    def snapshot(self) -> dict:
        """The whole dynamic state on the host: elements, bonds, projectiles, the neighbour
        grid and lists, the guards, the live debris and the clocks; `restore` returns to it
        bit for bit (the next substeps are those of the run it was taken from)."""
        g = self.guards
        out = {"state": self.state.snapshot(), "grid": read_fields(self.grid), "guards": read_fields(g),
               "debris_clock": self.debris_clock, "substeps_unchecked": self.substeps_unchecked,
               "energy_budget": g.energy_budget, "driven": g.driven}
        if self.crushing:
            live = min(int(self.debris.count[None]), self.debris.capacity)
            out["debris"] = read_fields(self.debris, {name: live for name, f in fields_of(self.debris).items()
                                                      if f.shape})
        return out

    def restore(self, snapshot: dict):
        """Back to a `snapshot()` of this world."""
        self.state.restore(snapshot["state"])
        write_fields(self.grid, snapshot["grid"])
        write_fields(self.guards, snapshot["guards"])
        if self.crushing:
            write_fields(self.debris, snapshot["debris"])
        self.debris_clock, self.substeps_unchecked = snapshot["debris_clock"], snapshot["substeps_unchecked"]
        self.guards.energy_budget, self.guards.driven = snapshot["energy_budget"], snapshot["driven"]

    def settle(self, duration: float, damping_rate: float) -> dict:
        """Let the object come to rest under gravity (bonds unbreakable, heavy damping) and make
        that the state `reset` returns to: a scene then starts in static equilibrium instead of
        being dropped into its own weight, whose dynamic overshoot would break its base.
        Returns the settled displacements and orientations and the largest residual speed."""
        m = self.model
        m.relax(damping_rate)
        self.advance(duration)
        m.set_parameters()
        now = read_fields(self.state, names=("u", "q", "v"))
        settled = {"u": now["u"], "q": now["q"], "residual_speed": np.array(float(np.abs(now["v"]).max()))}
        self.set_initial(settled["u"], settled["q"])
        return settled

    def set_initial(self, u, q):
        """Make displacements u and orientations q (at rest) the state `reset` returns to."""
        self.initial["u"] = np.ascontiguousarray(u, np.float32)
        self.initial["q"] = np.ascontiguousarray(q, np.float32)
        self.reset()

    def set_state(self, x=None, v=None, q=None, w=None):
        """Overwrite element state from numpy arrays (tests, prescribed kinematics)."""
        self.grid.invalidate()  # positions may jump: rebuild the neighbour lists
        self.guards.energy_budget = None
        host = self.model.host
        # a kinematic element given a velocity does work on the object: no energy bound then
        if v is not None:
            self.guards.driven = bool(np.any(np.asarray(v)[host["kinematic"] == 1] != 0.0))
        u = None if x is None else np.asarray(x) - host["rest_position"]
        given = {name: np.asarray(value, np.float32)
                 for name, value in (("u", u), ("v", v), ("q", q), ("w", w)) if value is not None}
        write_fields(self.state, given, names=given)

    def throw(self, projectile: Projectile):
        """Activate a projectile slot (the oldest one is reused when the pool is full)."""
        s = self.state
        slot = s.projectiles_used % s.n_projectiles
        s.projectiles_used += 1
        if self.guards.energy_budget is not None:
            # the host's copy, as the field holds it (a Python-scope read compiles an accessor)
            g = np.asarray(self.model.parameters.values["gravity"], np.float32).astype(np.float64)
            self.guards.energy_budget += projectile.mass * (
                0.5 * float(np.dot(projectile.velocity, projectile.velocity)) - float(np.dot(g, projectile.position)))
        s.spawn(slot, projectile.position, projectile.velocity, projectile.radius, projectile.mass)
        return slot

    def substeps_for(self, frame_dt: float, dt_max: float | None = None) -> tuple[int, float]:
        """(count, dt) of equal substeps covering frame_dt without exceeding dt_max (default:
        the solver's own step, self.dt_max)."""
        count = max(1, int(math.ceil(frame_dt / (dt_max or self.dt_max) - 1e-9)))
        return count, frame_dt / count

    def substep(self, dt: float, t: float, debris_dt: float = 0.0):
        """One substep of dt at time t (the clock is the caller's); debris moves by debris_dt."""
        self.integrator.substep(dt, t, debris_dt)

    def advance(self, duration: float, megakernel: bool = True, max_substeps: int | None = None,
                dt_max: float | None = None):
        """Advance by `duration` seconds in equal substeps of at most dt_max (default: the
        solver's stable step; no host sync inside); with max_substeps, stop after that many
        (less simulated time: slow motion). Returns the substeps taken."""
        count, dt = self.substeps_for(duration, dt_max)
        if max_substeps is not None:
            count = max(1, min(count, int(max_substeps)))
        step = self.integrator.substep if megakernel else self.integrator.substep_separate
        s, guards = self.state, self.guards
        for k in range(count):
            # debris moves with the time gathered since its last step (also at a frame's end)
            self.debris_clock += dt
            debris_dt = 0.0
            if k % DEBRIS_EVERY == DEBRIS_EVERY - 1 or k == count - 1:
                debris_dt, self.debris_clock = self.debris_clock, 0.0
            step(dt, s.time, debris_dt)
            s.time += dt
            if guards.energy_budget is None and guards.applies():
                guards.energy_budget = self.total_energy()  # once per reset: one sync
        guards.check_finite(s.time, self.dt_limit)
        self.substeps_unchecked += count
        if self.substeps_unchecked >= ENERGY_CHECK_SUBSTEPS:
            self.check_energy()
            self.substeps_unchecked = 0
        return count

    def check_energy(self):
        """Raise SimulationError when the energy grew past the guard's budget (guards.ENERGY_GUARD)."""
        if self.guards.energy_budget is not None and self.guards.applies():
            self.guards.check_energy(self.total_energy(), self.time, self.dt_limit)

    def check_finite(self):
        """Raise SimulationError naming the first element, projectile or debris piece whose
        state is not finite."""
        self.guards.check_finite(self.time, self.dt_limit)

    def total_energy(self) -> float:
        """Kinetic, elastic and gravitational energy of the elements and balls, J (one
        reduction; gravity's zero at the ground, where every body is above it)."""
        self.guards.reduce()
        t, _ = self.guards.read()
        return t["kinetic"] + t["bond"] + t["contact"] + t["gravity"] + t["ball_potential"]

    # ------------------------------------------------------------------ diagnostics
    def stats(self) -> FrameStats:
        """Totals for the current state: energies are those at the start of the last substep."""
        self.guards.reduce()
        totals, counts = self.guards.read()
        crush = {}
        if self.crushing:
            crush = dict(elements_crushed=counts["crushed"],
                         debris_alive=min(counts["debris_spawned"], self.debris.capacity),
                         debris_overflow=counts["debris_overflow"], mass_debris=totals["mass_debris"],
                         mass_dust=float(self.state.mass_to_dust[None]))
        return FrameStats(
            t=self.time, elements_alive=counts["alive"], bonds_intact=counts["intact"],
            elements_asleep=counts["asleep"],
            bonds_broken={name: counts["broken_" + name] for name in bondlib.MODES},
            kinetic_energy=totals["kinetic"], elastic_energy=totals["bond"] + totals["contact"],
            gravity_energy=totals["gravity"], grid_overflow=counts["grid_overflow"],
            mass_elements=totals["mass_elements"], **crush)

    def break_log(self) -> dict:
        """Logged breaks sorted by (time, bond): bond, mode name, time (s), position (m); with
        `count`, every break so far, and `truncated`, whether the log was too small for them."""
        s = self.state
        total = int(s.log_count[None])
        log = read_fields(s, dict.fromkeys(LOG_FIELDS, min(total, s.log_capacity)), names=LOG_FIELDS)
        order = np.lexsort((log["log_bond"], log["log_time"]))
        return {"bond": log["log_bond"][order], "mode": [bondlib.MODES[m - 1] for m in log["log_mode"][order]],
                "time": log["log_time"][order], "position": log["log_position"][order],
                "count": total, "truncated": total > s.log_capacity}

    def read_state(self) -> dict:
        """Element and projectile state as numpy arrays: x (absolute positions, m), v, q, w,
        bond_state, proj_x, proj_v, proj_active (one sync; not for the frame loop)."""
        out = read_fields(self.state, names=("u", "v", "q", "w", "bond_state", "proj_x", "proj_v", "proj_active"))
        out["x"] = self.model.host["rest_position"] + out.pop("u")
        out["bond_state"] = out["bond_state"][:self.n_bonds]
        return out
