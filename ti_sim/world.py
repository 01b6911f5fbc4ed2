"""The EDEM world: fields for elements, bonds and projectiles, and the per-substep megakernel.

Static data (rest frames, stiffness, limits, masses) is uploaded once; dynamic state (pose,
velocity, broken flags, energies) is advanced by `substep`, one kernel launch whose top-level
loops build the neighbour grid, evaluate bonds, gather forces and integrate. Forces are
gathered per element (no float atomics), so a CPU run is bit-for-bit repeatable.
"""

import math
from dataclasses import dataclass

import numpy as np
import taichi as ti

from . import bonds as bondlib
from . import crushing
from . import debris as debrislib
from .config import ConfigError, CrushConfig, MaterialConfig, Projectile, SimulationError, SolverConfig
from .contacts import contact_force, contact_stiffness, damping_coefficient, effective_radius
from .rigid import quat_from_rotvec, quat_mul, vec3, vec4

NEIGHBOR_SKIN = 0.25
"""Verlet skin as a fraction of the mean element radius: larger means fewer rebuilds but more
candidates per element."""

MAX_PIECES_PER_ELEMENT = 4096
"""Debris pieces one crushed element may spawn; the rest of its mass goes to dust."""

GROUND_RADIUS = 1.0e6
"""Radius standing in for the rigid ground in r_eff = 2 r_i r_j / (r_i + r_j) (-> 2 r_i)."""

STAGES = ("grid_decide", "grid_clear", "grid_insert", "grid_sort", "neighbor_lists", "sleep", "bonds",
          "element_forces", "projectile_forces", "integrate", "crush", "debris")
"""Top-level loops of one substep, in order; the megakernel runs them in one launch (crush and
debris are compiled in only when the scene crushes, sleep only when sleeping is on)."""

WAKE_ACCELERATION = 0.1
"""m/s^2: a sleeper wakes when the pull of its bonds changes by this much per unit mass. Above
float32 noise of the bond forces (about 0.01 m/s^2 on the wall), and small: an element it
leaves asleep would have moved under 0.5 mm in the default sleep_time."""

ENERGY_GUARD = 2.0
"""A frame ending with its energy grown by more than (ENERGY_GUARD - 1) times the energy the
scene was given (its state after the first substep since a reset, plus every ball thrown
since; at least the energy of lifting the object by one element radius) stops the run: a
divergence that stays finite. The violent inputs of bench stress peak at 0.96 of the budget."""

ENERGY_CHECK_SUBSTEPS = 128
"""Substeps between energy checks (at a frame's end): every frame when a frame is a full 1/30 s,
every few when the window simulates a few substeps per frame (a check costs a reduction and a
read, about 2 ms on the wall)."""

DEBRIS_EVERY = 8
"""Debris moves every this many substeps (with that many times dt): points need no elastic
stability limit, only to move less than an element radius per step."""


NONE_BAD = 2 ** 31 - 1
"""check_finite's "no index" sentinel."""


@ti.func
def _finite(v):
    """True when no component is inf or NaN: tested on the exponent bits, which fast-math
    compilation cannot fold away as it may `x == x`."""
    ok = True
    for c in ti.static(range(v.n)):
        if ti.bit_cast(v[c], ti.i32) & 0x7F800000 == 0x7F800000:
            ok = False
    return ok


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
    is zero); strength_scale: (B,) per-bond multiplier p of the break limits (1 = none)."""

    def __init__(self, packing, material: MaterialConfig, solver: SolverConfig,
                 kinematic=None, strength_scale=None, crush: CrushConfig | None = None,
                 dust=None, seed: int = 0):
        self.material, self.solver = material, solver
        self.crush = crush if crush is not None and crush.enabled else None
        self.dust = dust  # a DustGrid, or None: no dust stage is compiled
        self.crushing, self.has_dust = self.crush is not None, dust is not None  # ti.static flags
        self.sleeping = solver.sleep_speed > 0.0
        self.seed = seed
        n = packing.positions.shape[0]
        mass, inertia = bondlib.element_mass_properties(packing.volumes, material.density)
        kin = np.zeros(n, bool) if kinematic is None else np.asarray(kinematic, bool)
        consts = bondlib.bond_constants(packing, material, mass, inertia, strength_scale)
        self.n_elements, self.n_bonds = n, len(consts["pair"])
        self.total_mass = float(mass.sum())
        r_min = float(packing.radii.min())
        self.omega_max, self.gamma_max = bondlib.stability_limits(packing, consts, mass, inertia, material,
                                                                     ground=solver.ground)
        self.dt_limit = float(bondlib.stable_step(self.omega_max, self.gamma_max))
        if solver.dt is not None and solver.dt > self.dt_limit:
            raise ConfigError(f"solver.dt = {solver.dt:.3g} s is above the stable limit "
                              f"{self.dt_limit:.3g} s of this material and packing; use at most "
                              f"{self.dt_limit:.3g} s or leave dt unset to sub-step automatically.")
        self.dt_max = solver.dt if solver.dt is not None else solver.dt_safety * self.dt_limit
        self.max_radius = float(packing.radii.max())
        self.skin = NEIGHBOR_SKIN * float(packing.radii.mean())
        self.cell_size = 2.0 * self.max_radius
        self._allocate(n, max(self.n_bonds, 1), solver)
        if self.crush is not None:
            c = self.crush
            self.volume.from_numpy(packing.volumes.astype(np.float32))
            self.element_size.from_numpy(np.cbrt(packing.volumes).astype(np.float32))
            self.crush_threshold.from_numpy(crushing.crush_energy(
                packing.volumes, c.distribution_modulus, c.finest_size, c.surface_energy).astype(np.float32))
        self._upload(packing, mass, inertia, kin, consts)
        self.min_radius = r_min

    # ------------------------------------------------------------------ fields
    def _allocate(self, n, nb, solver):
        f32, i32 = ti.f32, ti.i32
        # static model
        self.rest_position = ti.Vector.field(3, f32, n)
        self.radius = ti.field(f32, n)
        self.mass = ti.field(f32, n)
        self.inv_mass = ti.field(f32, n)
        self.inv_inertia = ti.field(f32, n)
        self.inertia = ti.field(f32, n)
        self.kinematic = ti.field(i32, n)
        self.bond_offset = ti.field(i32, n + 1)  # element -> its bonds, CSR
        self.bond_slot = ti.field(i32, 2 * nb)
        self.bond_pair = ti.Vector.field(2, i32, nb)
        self.rest_offset = ti.Vector.field(3, f32, nb)  # x0_j - x0_i, m
        self.rest_length = ti.field(f32, nb)
        self.attach_i = ti.Vector.field(3, f32, nb)
        self.attach_j = ti.Vector.field(3, f32, nb)
        self.stiffness = ti.Vector.field(4, f32, nb)
        self.damping = ti.Vector.field(4, f32, nb)
        self.limit = ti.Vector.field(4, f32, nb)
        # dynamic state
        # displacement from the rest position, m: stored instead of the position so that small
        # motions far from the origin keep float32 precision (x += v dt would round them away)
        self.u = ti.Vector.field(3, f32, n)
        self.v = ti.Vector.field(3, f32, n)
        self.q = ti.Vector.field(4, f32, n)
        self.w = ti.Vector.field(3, f32, n)
        self.force = ti.Vector.field(3, f32, n)
        self.torque = ti.Vector.field(3, f32, n)
        self.alive = ti.field(i32, n)            # 0 once crushed: no contacts, no drawing
        if self.sleeping:
            # `asleep` as integrated last substep, `asleep_next` decided this substep (double-
            # buffered, so the wake test reads every neighbour's state of one instant)
            self.asleep = ti.field(i32, n)
            self.asleep_next = ti.field(i32, n)
            self.calm_time = ti.field(f32, n)        # s below the sleep speed
            self.sleep_force = ti.Vector.field(3, f32, n)   # bond force and torque when it
            self.sleep_torque = ti.Vector.field(3, f32, n)  # fell asleep: a change wakes it
        if self.crush is not None:
            self.volume = ti.field(f32, n)          # m^3, clipped cell
            self.element_size = ti.field(f32, n)    # m, cube root of the volume
            self.crush_threshold = ti.field(f32, n)  # J, stored energy that crushes it
            self.crush_pending = ti.field(i32, n)
            self.crush_top_size = ti.field(f32, n)  # m, x_max of its product
            self.crushed_count = ti.field(i32, ())
            self.mass_to_dust = ti.field(f32, ())    # kg from crushed elements and overflow
            self.debris = debrislib.DebrisPool(self.crush.debris_capacity)
        self.kinetic = ti.field(f32, n)          # J, at the substep's start time
        self.gravity_energy = ti.field(f32, n)   # J, -m g.x
        self.contact_energy = ti.field(f32, n)   # J, this element's share
        self.bond_state = ti.field(i32, nb)      # 0 intact, else the break mode
        self.bond_force = ti.Vector.field(3, f32, nb)  # on element i; j gets the negative
        self.bond_torque_i = ti.Vector.field(3, f32, nb)
        self.bond_torque_j = ti.Vector.field(3, f32, nb)
        self.bond_energy = ti.field(f32, nb)
        # projectiles (rigid balls; spin ignored)
        p = solver.max_projectiles
        self.n_projectiles = p
        self.proj_x = ti.Vector.field(3, f32, p)
        self.proj_v = ti.Vector.field(3, f32, p)
        self.proj_radius = ti.field(f32, p)
        self.proj_mass = ti.field(f32, p)
        self.proj_active = ti.field(i32, p)
        self.proj_force = ti.Vector.field(3, f32, p)
        self.proj_kinetic = ti.field(f32, p)
        # hashed neighbour grid
        self.table_size = 1 << max(4, int(math.ceil(math.log2(2 * n))))
        self.cell_capacity = solver.cell_capacity
        self.cell_count = ti.field(i32, self.table_size)
        self.cell_items = ti.field(i32, (self.table_size, solver.cell_capacity))
        self.grid_cell = ti.Vector.field(3, i32, n)  # cell each element was binned in
        # 0 when its bucket was full: it then takes no contacts at all, since nothing walking
        # the grid (elements, balls) can find it and a one-sided contact would make energy
        self.in_grid = ti.field(i32, n)
        # Verlet lists: contact candidates within r_i + r_j + skin, rebuilt (with the grid) only
        # when some element has moved more than skin / 2 since the last build
        self.neighbor_capacity = solver.neighbor_capacity
        self.neighbor_count = ti.field(i32, n)
        self.neighbors = ti.field(i32, (n, solver.neighbor_capacity))
        self.binned_u = ti.Vector.field(3, f32, n)
        self.drift_exceeded = ti.field(i32, ())
        self.rebuild = ti.field(i32, ())
        self.rebuilds = ti.field(i32, ())
        # run-time parameters (0-D, so sliders never recompile)
        self.gravity = ti.Vector.field(3, f32, ())
        self.youngs_modulus = ti.field(f32, ())
        self.contact_zeta = ti.field(f32, ())
        self.friction = ti.field(f32, ())
        self.global_damping = ti.field(f32, ())
        self.sleep_speed = ti.field(f32, ())
        # diagnostics
        self.broken_count = ti.field(i32, len(bondlib.MODES) + 1)
        self.grid_overflow = ti.field(i32, ())
        cap = solver.break_log_capacity
        self.log_capacity = cap
        self.log_count = ti.field(i32, ())
        self.log_bond = ti.field(i32, cap)
        self.log_mode = ti.field(i32, cap)
        self.log_time = ti.field(f32, cap)
        self.log_position = ti.Vector.field(3, f32, cap)
        # NaN guard: the lowest element whose state entered a substep non-finite, in the first
        # substep that had one (frozen after it, so it names the origin and not the spread);
        # then the lowest bad projectile and debris index, found by check_finite
        self.first_nonfinite = ti.field(i32, 3)
        self.nonfinite_frozen = ti.field(i32, ())
        self.nonfinite_time = ti.field(f32, ())
        self.totals = ti.field(f32, 6)  # kinetic, bond, contact, gravity energy; live, debris mass
        self.alive_total = ti.field(i32, ())
        self.asleep_total = ti.field(i32, ())
        self.intact_total = ti.field(i32, ())

    def _upload(self, packing, mass, inertia, kin, consts):
        n = self.n_elements
        pos = packing.positions.astype(np.float32)
        self.rest_position.from_numpy(pos)
        self.radius.from_numpy(packing.radii.astype(np.float32))
        self.mass.from_numpy(mass.astype(np.float32))
        self.inertia.from_numpy(inertia.astype(np.float32))
        self.inv_mass.from_numpy(np.where(kin, 0.0, 1.0 / mass).astype(np.float32))
        self.inv_inertia.from_numpy(np.where(kin, 0.0, 1.0 / inertia).astype(np.float32))
        self.kinematic.from_numpy(kin.astype(np.int32))
        if self.n_bonds:
            pair = consts["pair"]
            ends = np.concatenate([pair[:, 0], pair[:, 1]])
            ids = np.concatenate([np.arange(self.n_bonds)] * 2)
            order = np.lexsort((ids, ends))  # per element, bonds in index order: deterministic sums
            offset = np.zeros(n + 1, np.int32)
            np.cumsum(np.bincount(ends, minlength=n), out=offset[1:])
            self.bond_offset.from_numpy(offset)
            self.bond_slot.from_numpy(ids[order].astype(np.int32))
            self.bond_pair.from_numpy(pair)
            self.rest_offset.from_numpy((packing.positions[pair[:, 1]].astype(np.float64)
                                         - packing.positions[pair[:, 0]]).astype(np.float32))
            for name in ("rest_length", "attach_i", "attach_j", "stiffness", "damping", "limit"):
                getattr(self, name).from_numpy(consts[name])
        else:
            self.bond_offset.from_numpy(np.zeros(n + 1, np.int32))
        self.initial = {"alive": np.ones(n, np.int32), "u": np.zeros((n, 3), np.float32), "v": np.zeros((n, 3), np.float32),
                        "q": np.tile(np.array([1, 0, 0, 0], np.float32), (n, 1)),
                        "w": np.zeros((n, 3), np.float32)}
        self.set_parameters()
        self.reset()

    # ------------------------------------------------------------------ host API
    def set_parameters(self, gravity=None, youngs_modulus=None, restitution=None, friction=None,
                       global_damping=None):
        """Run-time knobs (0-D fields). Contact stiffness follows E; bonds keep their own."""
        m, s = self.material, self.solver
        self.gravity[None] = gravity if gravity is not None else s.gravity
        self.youngs_modulus[None] = youngs_modulus if youngs_modulus is not None else m.youngs_modulus
        e = restitution if restitution is not None else m.restitution
        self.contact_zeta[None] = -math.log(e) / math.sqrt(math.pi ** 2 + math.log(e) ** 2)
        self.friction[None] = friction if friction is not None else m.friction
        self.global_damping[None] = global_damping if global_damping is not None else s.global_damping
        self.sleep_speed[None] = s.sleep_speed

    def reset(self):
        """Back to the rest state: all bonds intact, no projectiles, t = 0."""
        for name, value in self.initial.items():
            getattr(self, name).from_numpy(value)
        self._reset_state()
        if self.crush is not None:
            self.debris.clear()
        self.time = 0.0
        self.debris_clock = 0.0
        self.projectiles_used = 0
        self.energy_budget = None  # J; set after the next substep (see check_energy)
        self.substeps_unchecked = 0
        self.driven = False

    @ti.kernel
    def _reset_state(self):
        for b in self.bond_state:
            self.bond_state[b] = bondlib.INTACT
            self.bond_energy[b] = 0.0
        for p in self.proj_active:
            self.proj_active[p] = 0
            self.proj_radius[p] = 0.0  # inactive balls are not drawn
            self.proj_kinetic[p] = 0.0
        for i in self.kinetic:
            if ti.static(self.sleeping):
                self.asleep[i] = 0
                self.asleep_next[i] = 0
                self.calm_time[i] = 0.0
            self.kinetic[i] = 0.0
            self.contact_energy[i] = 0.0
            self.gravity_energy[i] = 0.0
        for k in self.broken_count:
            self.broken_count[k] = 0
        self.log_count[None] = 0
        self.grid_overflow[None] = 0
        for k in self.first_nonfinite:
            self.first_nonfinite[k] = NONE_BAD
        self.nonfinite_frozen[None] = 0
        self.nonfinite_time[None] = -1.0
        self.drift_exceeded[None] = 1
        self.rebuilds[None] = 0
        if ti.static(self.crushing):
            for i in self.crush_pending:
                self.crush_pending[i] = 0
            self.crushed_count[None] = 0
            self.mass_to_dust[None] = 0.0

    def set_strength_scale(self, scale):
        """New per-bond multipliers p of the break limits, (B,) or None for p = 1; no
        recompile (the window's control sliders apply them on reset)."""
        scale = np.ones(self.n_bonds) if scale is None else scale
        self.limit.from_numpy(bondlib.break_limits(self.material, scale))

    def settle(self, duration: float, damping_rate: float) -> dict:
        """Let the object come to rest under gravity (bonds unbreakable, heavy damping) and make
        that the state `reset` returns to: a scene then starts in static equilibrium instead of
        being dropped into its own weight, whose dynamic overshoot would break its base.
        Returns the settled displacements and orientations and the largest residual speed."""
        limits = self.limit.to_numpy()
        self.limit.from_numpy(limits * 1e6)
        self.global_damping[None] = damping_rate
        self.sleep_speed[None] = 0.0  # damped motion is slow long before it has converged
        self.advance(duration)
        self.limit.from_numpy(limits)
        self.set_parameters()
        settled = {"u": self.u.to_numpy(), "q": self.q.to_numpy(),
                   "residual_speed": np.array(float(np.abs(self.v.to_numpy()).max()))}
        self.set_initial(settled["u"], settled["q"])
        return settled

    def set_initial(self, u, q):
        """Make displacements u and orientations q (at rest) the state `reset` returns to."""
        self.initial["u"] = np.ascontiguousarray(u, np.float32)
        self.initial["q"] = np.ascontiguousarray(q, np.float32)
        self.reset()

    def set_state(self, x=None, v=None, q=None, w=None):
        """Overwrite element state from numpy arrays (tests, prescribed kinematics)."""
        self.drift_exceeded[None] = 1  # positions may jump: rebuild the neighbour lists
        self.energy_budget = None
        # a kinematic element given a velocity does work on the object: no energy bound then
        if v is not None:
            self.driven = bool(np.any(np.asarray(v)[self.kinematic.to_numpy() == 1] != 0.0))
        if x is not None:
            self.u.from_numpy(np.ascontiguousarray(x - self.rest_position.to_numpy(), np.float32))
        for name, value in (("v", v), ("q", q), ("w", w)):
            if value is not None:
                getattr(self, name).from_numpy(np.ascontiguousarray(value, np.float32))

    def throw(self, projectile: Projectile):
        """Activate a projectile slot (the oldest one is reused when the pool is full)."""
        slot = self.projectiles_used % self.n_projectiles
        self.projectiles_used += 1
        if self.energy_budget is not None:
            g = np.asarray(self.gravity[None].to_numpy(), np.float64)
            self.energy_budget += projectile.mass * (0.5 * float(np.dot(projectile.velocity, projectile.velocity))
                                                     - float(np.dot(g, projectile.position)))
        self._spawn(slot, ti.Vector(projectile.position), ti.Vector(projectile.velocity),
                    projectile.radius, projectile.mass)
        return slot

    @ti.kernel
    def _spawn(self, slot: ti.i32, position: vec3, velocity: vec3, radius: ti.f32, mass: ti.f32):
        self.proj_x[slot] = position
        self.proj_v[slot] = velocity
        self.proj_radius[slot] = radius
        self.proj_mass[slot] = mass
        self.proj_active[slot] = 1
        self.proj_force[slot] = vec3(0.0)

    def substeps_for(self, frame_dt: float, dt_max: float | None = None) -> tuple[int, float]:
        """(count, dt) of equal substeps covering frame_dt without exceeding dt_max (default:
        the solver's own step, self.dt_max)."""
        count = max(1, int(math.ceil(frame_dt / (dt_max or self.dt_max) - 1e-9)))
        return count, frame_dt / count

    def advance(self, duration: float, megakernel: bool = True, max_substeps: int | None = None,
                dt_max: float | None = None):
        """Advance by `duration` seconds in equal substeps of at most dt_max (default: the
        solver's stable step; no host sync inside); with max_substeps, stop after that many
        (less simulated time: slow motion)."""
        count, dt = self.substeps_for(duration, dt_max)
        if max_substeps is not None:
            count = max(1, min(count, int(max_substeps)))
        step = self.substep if megakernel else self.substep_separate
        for k in range(count):
            # debris moves with the time gathered since its last step (also at a frame's end)
            self.debris_clock += dt
            debris_dt = 0.0
            if k % DEBRIS_EVERY == DEBRIS_EVERY - 1 or k == count - 1:
                debris_dt, self.debris_clock = self.debris_clock, 0.0
            step(dt, self.time, debris_dt)
            self.time += dt
            if self.energy_budget is None and self.guards_energy():
                self.energy_budget = self.total_energy()  # once per reset: one sync
        self.check_finite()
        self.substeps_unchecked += count
        if self.substeps_unchecked >= ENERGY_CHECK_SUBSTEPS:
            self.check_energy()
            self.substeps_unchecked = 0
        return count

    def total_energy(self) -> float:
        """Kinetic, elastic and gravitational energy of the elements and balls, J (one
        reduction; gravity's zero at the ground, where every body is above it)."""
        s = self.stats()
        g = self.gravity[None].to_numpy()
        balls = self.proj_active.to_numpy() == 1
        lift = -(self.proj_x.to_numpy()[balls] @ g) * self.proj_mass.to_numpy()[balls]
        return s.kinetic_energy + s.elastic_energy + s.gravity_energy + float(lift.sum())

    def guards_energy(self) -> bool:
        """Whether the energy bound applies: not while a kinematic element is driven (it does
        work) or damping relaxes the object."""
        return not self.driven and self.global_damping[None] == 0.0

    def check_energy(self):
        """Raise SimulationError when the frame's energy grew past the budget (see
        ENERGY_GUARD): a divergence that has not reached inf yet; names the fastest element."""
        if self.energy_budget is None or not self.guards_energy():
            return
        energy = self.total_energy()
        scale = max(abs(self.energy_budget), self.total_mass * max(float(np.linalg.norm(
            self.gravity[None].to_numpy())), 1.0) * self.max_radius)
        if energy - self.energy_budget > (ENERGY_GUARD - 1.0) * scale:
            speed = np.linalg.norm(self.v.to_numpy(), axis=1) * self.alive.to_numpy()
            i = int(np.argmax(speed))
            rest = np.round(self.rest_position[i].to_numpy(), 3).tolist()
            raise SimulationError(
                f"element {i} (rest position {rest} m) moves at {speed[i]:.3g} m/s: the total energy "
                f"{energy:.3g} J has grown past {ENERGY_GUARD:g} times what the scene was given "
                f"({self.energy_budget:.3g} J) by t = {self.time:.4f} s, so the step diverged (a violent "
                f"input or a dt above the stable {self.dt_limit:.3g} s).")
    def check_finite(self):
        """Raise SimulationError naming the first element (then projectile, debris piece) whose
        state is not finite; one small kernel and one read, so a NaN is caught in the frame
        that made it instead of spreading through the contacts into every element."""
        self._find_nonfinite()
        bad = self.first_nonfinite.to_numpy()
        if bad[0] < NONE_BAD:
            i = int(bad[0])
            when = float(self.nonfinite_time[None])  # the substep that found it, if one did
            when = self.time if when < 0.0 else when
            values = {name: getattr(self, name)[i] for name in ("u", "v", "q", "w")}
            which = [n for n, value in values.items() if not np.all(np.isfinite(value.to_numpy()))]
            names = {"u": "position", "v": "velocity", "q": "orientation", "w": "angular velocity"}
            rest = np.round(self.rest_position[i].to_numpy(), 3).tolist()
            raise SimulationError(
                f"element {i} (rest position {rest} m) has a non-finite "
                f"{', '.join(names[n] for n in which) or 'state'} at t = {when:.4f} s: the "
                f"step diverged (a violent input or a dt above the stable {self.dt_limit:.3g} s).")
        if bad[1] < NONE_BAD:
            raise SimulationError(f"projectile {int(bad[1])} has a non-finite position or velocity at "
                                  f"t = {self.time:.4f} s.")
        if bad[2] < NONE_BAD:
            raise SimulationError(f"debris piece {int(bad[2])} has a non-finite position or velocity "
                                  f"at t = {self.time:.4f} s.")

    @ti.kernel
    def _find_nonfinite(self):
        self.first_nonfinite[1] = NONE_BAD
        self.first_nonfinite[2] = NONE_BAD
        recorded = self.first_nonfinite[0] != NONE_BAD  # by a substep: keep the origin
        for i in self.u:
            if not recorded and self.alive[i] and not (_finite(self.u[i]) and _finite(self.v[i]) and _finite(self.q[i])
                                      and _finite(self.w[i])):
                ti.atomic_min(self.first_nonfinite[0], i)
        for p in self.proj_x:
            if self.proj_active[p] and not (_finite(self.proj_x[p]) and _finite(self.proj_v[p])):
                ti.atomic_min(self.first_nonfinite[1], p)
        if ti.static(self.crushing):
            for k in range(self.debris.live_count()):
                if not (_finite(self.debris.x[k]) and _finite(self.debris.v[k])):
                    ti.atomic_min(self.first_nonfinite[2], k)

    def substep_separate(self, dt, t, debris_dt=0.0):
        """The same stages as `substep`, one kernel launch each (benchmark baseline)."""
        for stage in self._stage_kernels:
            stage(dt, t, debris_dt)

    # ------------------------------------------------------------------ the substep
    @ti.func
    def position(self, i):
        return self.rest_position[i] + self.u[i]

    @ti.func
    def cell_of(self, p):
        return ti.floor(p / self.cell_size, ti.i32)

    @ti.func
    def bucket_of(self, c):
        h = (c[0] * 73856093) ^ (c[1] * 19349663) ^ (c[2] * 83492791)
        return h & (self.table_size - 1)

    @ti.func
    def stage_grid_decide(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        for _ in range(1):
            if self.first_nonfinite[0] != NONE_BAD:
                self.nonfinite_frozen[None] = 1
            self.rebuild[None] = self.drift_exceeded[None]
            if self.rebuild[None]:
                self.drift_exceeded[None] = 0
                self.rebuilds[None] += 1

    @ti.func
    def stage_grid_clear(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        for h in self.cell_count:
            if self.rebuild[None]:
                self.cell_count[h] = 0

    @ti.func
    def stage_grid_insert(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        for i in self.u:
            if self.rebuild[None]:
                cell = self.cell_of(self.position(i))
                self.grid_cell[i] = cell
                self.binned_u[i] = self.u[i]
                h = self.bucket_of(cell)
                slot = ti.atomic_add(self.cell_count[h], 1)
                self.in_grid[i] = 1 if slot < self.cell_capacity else 0
                if slot < self.cell_capacity:
                    self.cell_items[h, slot] = i
                else:
                    ti.atomic_add(self.grid_overflow[None], 1)

    @ti.func
    def stage_grid_sort(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        # insertion order depends on threads; sorting each bucket makes force sums repeatable
        for h in self.cell_count:
            count = ti.min(self.cell_count[h], self.cell_capacity) if self.rebuild[None] else 0
            for a in range(1, count):
                key = self.cell_items[h, a]
                b = a - 1
                while b >= 0 and self.cell_items[h, b] > key:
                    self.cell_items[h, b + 1] = self.cell_items[h, b]
                    b -= 1
                self.cell_items[h, b + 1] = key

    @ti.func
    def stage_neighbor_lists(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        for i in self.u:
            if self.rebuild[None]:
                xi, ri = self.position(i), self.radius[i]
                reach = ri + self.max_radius + self.skin
                lo, hi = self.cell_of(xi - reach), self.cell_of(xi + reach)
                count = 0
                if not (self.alive[i] and self.in_grid[i]):
                    hi = lo - 1  # an empty range
                for cx, cy, cz in ti.ndrange((lo[0], hi[0] + 1), (lo[1], hi[1] + 1), (lo[2], hi[2] + 1)):
                    cell = ti.Vector([cx, cy, cz])
                    h = self.bucket_of(cell)
                    for s in range(ti.min(self.cell_count[h], self.cell_capacity)):
                        j = self.cell_items[h, s]
                        # the cell test skips elements of another cell hashed to this bucket
                        if j != i and self.alive[j] and (self.position(j) - xi).norm() < ri + self.radius[j] + self.skin \
                                and (self.grid_cell[j] == cell).all():
                            if count < self.neighbor_capacity:
                                self.neighbors[i, count] = j
                                count += 1
                            else:
                                ti.atomic_add(self.grid_overflow[None], 1)
                self.neighbor_count[i] = count

    @ti.func
    def speed(self, i):
        """Fastest surface speed of element i, m/s."""
        return ti.max(self.v[i].norm(), self.w[i].norm() * self.radius[i])

    @ti.func
    def moving(self, j, threshold):
        return self.alive[j] and not self.asleep[j] and self.speed(j) > threshold

    @ti.func
    def still(self, i):
        """Asleep this substep (a crushed element is not: its bonds must see it go)."""
        s = False
        if ti.static(self.sleeping):
            s = self.alive[i] and self.asleep_next[i]
        return s

    @ti.func
    def bond_gather(self, i, force):
        """`force` plus i's bond forces, the sum of its bond torques, and its share of their
        strain energy (summed in bond order: the same run gives the same bits)."""
        torque, stored = vec3(0.0), 0.0
        for k in range(self.bond_offset[i], self.bond_offset[i + 1]):
            b = self.bond_slot[k]
            stored += 0.5 * self.bond_energy[b]
            if self.bond_pair[b][0] == i:
                force += self.bond_force[b]
                torque += self.bond_torque_i[b]
            else:
                force -= self.bond_force[b]
                torque += self.bond_torque_j[b]
        return force, torque, stored

    @ti.func
    def stage_sleep(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        # decides asleep_next from the state at the substep's start; nothing here writes what
        # another element reads, so the outcome is independent of thread order
        if ti.static(self.sleeping):
            for i in self.u:
                threshold = self.sleep_speed[None]
                asleep = 0
                if self.alive[i] and self.kinematic[i]:
                    asleep = 1 if self.speed(i) == 0.0 else 0  # anchored: still; driven: not
                elif self.alive[i] and self.asleep[i]:
                    asleep = 1
                    for k in range(self.bond_offset[i], self.bond_offset[i + 1]):
                        b = self.bond_slot[k]
                        j = self.bond_pair[b][0] + self.bond_pair[b][1] - i
                        if self.bond_state[b] == bondlib.INTACT and self.moving(j, threshold):
                            asleep = 0
                    xi, reach = self.position(i), self.radius[i] + self.skin
                    for s in range(self.neighbor_count[i]):
                        j = self.neighbors[i, s]
                        if self.moving(j, threshold) and (self.position(j) - xi).norm() < reach + self.radius[j]:
                            asleep = 0
                    for p in range(self.n_projectiles):
                        if self.proj_active[p] and (self.proj_x[p] - xi).norm() < reach + self.proj_radius[p]:
                            asleep = 0
                    if not asleep:
                        self.calm_time[i] = 0.0
                elif self.alive[i]:
                    # slow for sleep_time: a steady acceleration above sleep_speed / sleep_time
                    # would have carried it past sleep_speed within that time
                    if self.speed(i) < threshold:
                        self.calm_time[i] += dt
                        if self.calm_time[i] >= ti.static(self.solver.sleep_time):
                            asleep = 1
                    else:
                        self.calm_time[i] = 0.0
                self.asleep_next[i] = asleep

    @ti.func
    def stage_bonds(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        for b in range(self.n_bonds):
            i, j = self.bond_pair[b][0], self.bond_pair[b][1]
            if self.still(i) and self.still(j):
                continue  # both at rest: force, torques and energy stay as stored
            force, torque_i, torque_j, energy = vec3(0.0), vec3(0.0), vec3(0.0), 0.0
            if self.bond_state[b] == bondlib.INTACT:
                force, torque_i, torque_j, energy, measures_sqr = bondlib.bond_response(
                    self.u[i], self.u[j], self.rest_offset[b], self.q[i], self.q[j], self.v[i], self.v[j],
                    self.w[i], self.w[j], self.attach_i[b], self.attach_j[b],
                    self.rest_length[b], self.stiffness[b], self.damping[b])
                limit = self.limit[b]
                ratio = measures_sqr / (limit * limit)  # squared ratios: same order, same test
                mode = 0
                worst = 1.0
                for k in ti.static(range(4)):
                    if ratio[k] > worst:
                        worst = ratio[k]
                        mode = k + 1
                if not (self.alive[i] and self.alive[j]):
                    mode = bondlib.CRUSH
                if mode != 0:
                    if ti.static(self.has_dust):
                        if mode != bondlib.CRUSH:  # powder from the new crack faces
                            self.dust.deposit(0.5 * (self.position(i) + self.position(j)),
                                              self.dust.config.dust_per_joule * energy, 0.5 * (self.v[i] + self.v[j]))
                    self.bond_state[b] = mode
                    force, torque_i, torque_j, energy = vec3(0.0), vec3(0.0), vec3(0.0), 0.0
                    ti.atomic_add(self.broken_count[mode], 1)
                    slot = ti.atomic_add(self.log_count[None], 1)
                    if slot < self.log_capacity:
                        self.log_bond[slot] = b
                        self.log_mode[slot] = mode
                        self.log_time[slot] = t
                        self.log_position[slot] = 0.5 * (self.position(i) + self.position(j))
            self.bond_force[b] = force
            self.bond_torque_i[b] = torque_i
            self.bond_torque_j[b] = torque_j
            self.bond_energy[b] = energy

    @ti.func
    def bonded_intact(self, i, j):
        found = False
        for k in range(self.bond_offset[i], self.bond_offset[i + 1]):
            b = self.bond_slot[k]
            pair = self.bond_pair[b]
            if (pair[0] == j or pair[1] == j) and self.bond_state[b] == bondlib.INTACT:
                found = True
        return found

    @ti.func
    def element_projectile_contact(self, i, p):
        """Contact of element i with projectile p: (force on i, torque on i, energy)."""
        force, torque, energy = vec3(0.0), vec3(0.0), 0.0
        delta = self.proj_x[p] - self.position(i)
        dist = delta.norm()
        overlap = self.radius[i] + self.proj_radius[p] - dist
        if overlap > 0.0 and dist > 1e-9:
            normal = delta / dist
            r_eff = effective_radius(self.radius[i], self.proj_radius[p])
            k = contact_stiffness(self.youngs_modulus[None], r_eff)
            eta = damping_coefficient(k, 1.0 / self.mass[i], 1.0 / self.proj_mass[p], self.contact_zeta[None])
            arm_i = normal * (self.radius[i] - 0.5 * overlap)
            arm_p = -normal * (self.proj_radius[p] - 0.5 * overlap)
            force, torque, energy = contact_force(normal, overlap, arm_i, arm_p, self.v[i], self.proj_v[p],
                                                  self.w[i], vec3(0.0), k, eta, self.friction[None])
        return force, torque, energy

    @ti.func
    def ground_contact(self, x, v, w, radius, inv_mass):
        force, torque, energy = vec3(0.0), vec3(0.0), 0.0
        overlap = radius - x[1]
        if ti.static(self.solver.ground):
            if overlap > 0.0:
                normal = vec3(0.0, -1.0, 0.0)
                k = contact_stiffness(self.youngs_modulus[None], effective_radius(radius, GROUND_RADIUS))
                eta = damping_coefficient(k, inv_mass, 0.0, self.contact_zeta[None])
                arm = normal * (radius - 0.5 * overlap)
                force, torque, energy = contact_force(normal, overlap, arm, vec3(0.0), v, vec3(0.0), w,
                                                      vec3(0.0), k, eta, self.friction[None])
        return force, torque, energy

    @ti.func
    def stage_element_forces(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        for i in self.u:
            if ti.static(self.sleeping):
                if self.still(i) and not self.kinematic[i]:
                    # a sleeper wakes at once when the pull of its bonds changes (a neighbour
                    # awake and loading it, however slowly)
                    f_b, t_b, _ = self.bond_gather(i, vec3(0.0))
                    if not self.asleep[i]:  # fell asleep this substep
                        self.sleep_force[i] = f_b
                        self.sleep_torque[i] = t_b
                    elif ti.max((f_b - self.sleep_force[i]).norm() * self.inv_mass[i],
                                (t_b - self.sleep_torque[i]).norm() * self.inv_inertia[i] * self.radius[i]) \
                            > WAKE_ACCELERATION:
                        self.asleep_next[i] = 0
                        self.calm_time[i] = 0.0
            if self.still(i):
                continue  # not integrated this substep; its bonds' stored energy is unchanged
            xi, ri = self.position(i), self.radius[i]
            force, torque, stored = self.bond_gather(i, self.mass[i] * self.gravity[None])
            if ti.static(self.crushing):
                if self.alive[i] and not self.kinematic[i] and stored > self.crush_threshold[i]:
                    self.crush_pending[i] = 1
                    self.crush_top_size[i] = crushing.top_size_ti(
                        stored, self.volume[i], self.element_size[i], self.crush.distribution_modulus,
                        self.crush.finest_size, self.crush.surface_energy)
            energy = 0.0
            for s in range(self.neighbor_count[i]):
                j = self.neighbors[i, s]
                delta = self.position(j) - xi
                dist = delta.norm()
                overlap = ri + self.radius[j] - dist
                # nested tests: Taichi's `and` evaluates every operand, and the bond scan is dear
                if overlap > 0.0 and dist > 1e-9 and self.alive[j]:
                    if not self.bonded_intact(i, j):
                        normal = delta / dist
                        k_cn = contact_stiffness(self.youngs_modulus[None], effective_radius(ri, self.radius[j]))
                        eta = damping_coefficient(k_cn, 1.0 / self.mass[i], 1.0 / self.mass[j], self.contact_zeta[None])
                        arm_i = normal * (ri - 0.5 * overlap)
                        arm_j = -normal * (self.radius[j] - 0.5 * overlap)
                        f, tq, e = contact_force(normal, overlap, arm_i, arm_j, self.v[i], self.v[j],
                                                 self.w[i], self.w[j], k_cn, eta, self.friction[None])
                        force += f
                        torque += tq
                        energy += 0.5 * e
            f, tq, e = self.ground_contact(xi, self.v[i], self.w[i], ri, 1.0 / self.mass[i])
            force += f
            torque += tq
            energy += e
            for p in range(self.n_projectiles):
                if self.proj_active[p] and self.alive[i] and self.in_grid[i]:
                    f, tq, e = self.element_projectile_contact(i, p)
                    force += f
                    torque += tq
                    energy += e
            self.force[i] = force
            self.torque[i] = torque
            # a kinematic element is held by the world: its ground overlap stores no energy
            self.contact_energy[i] = energy if not self.kinematic[i] else 0.0

    @ti.func
    def stage_projectile_forces(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        for p in self.proj_x:
            force = vec3(0.0)
            if self.proj_active[p]:
                force = self.proj_mass[p] * self.gravity[None]
                # elements sit within skin / 2 of where they were binned
                reach = self.proj_radius[p] + self.max_radius + 0.5 * self.skin
                lo = self.cell_of(self.proj_x[p] - reach)
                hi = self.cell_of(self.proj_x[p] + reach)
                for cx, cy, cz in ti.ndrange((lo[0], hi[0] + 1), (lo[1], hi[1] + 1), (lo[2], hi[2] + 1)):
                    cell = ti.Vector([cx, cy, cz])
                    h = self.bucket_of(cell)
                    for s in range(ti.min(self.cell_count[h], self.cell_capacity)):
                        i = self.cell_items[h, s]
                        if (self.grid_cell[i] == cell).all() and self.alive[i]:
                            f, _, _ = self.element_projectile_contact(i, p)
                            force -= f
                f, _, _ = self.ground_contact(self.proj_x[p], self.proj_v[p], vec3(0.0),
                                              self.proj_radius[p], 1.0 / self.proj_mass[p])
                force += f
            self.proj_force[p] = force

    @ti.func
    def stage_integrate(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        # symplectic Euler: v(t+dt) from F(t), then x(t+dt) from v(t+dt); q by the exp map
        for i in self.u:
            v_old, w_old = self.v[i], self.w[i]
            still = self.still(i) and not self.kinematic[i]
            if not self.alive[i] or still:
                v_old, w_old = vec3(0.0), vec3(0.0)
            v_new, w_new = v_old, w_old
            if self.alive[i] and not self.nonfinite_frozen[None] and not (
                    _finite(self.u[i]) and _finite(v_old) and _finite(self.q[i]) and _finite(w_old)):
                ti.atomic_min(self.first_nonfinite[0], i)
                self.nonfinite_time[None] = t
            if not self.kinematic[i] and self.alive[i] and not still:
                damp = 1.0 / (1.0 + self.global_damping[None] * dt)
                v_new = (v_old + dt * self.inv_mass[i] * self.force[i]) * damp
                w_new = (w_old + dt * self.inv_inertia[i] * self.torque[i]) * damp
            # energies at time t use the average of the half-step velocities around t
            v_mid, w_mid = 0.5 * (v_old + v_new), 0.5 * (w_old + w_new)
            self.kinetic[i] = 0.5 * (self.mass[i] * v_mid.norm_sqr() + self.inertia[i] * w_mid.norm_sqr())
            self.gravity_energy[i] = -self.mass[i] * self.gravity[None].dot(self.position(i)) * self.alive[i]
            self.v[i] = v_new
            self.w[i] = w_new
            self.u[i] += dt * v_new
            if (self.u[i] - self.binned_u[i]).norm_sqr() > 0.25 * self.skin * self.skin:
                self.drift_exceeded[None] = 1  # every writer stores 1: no atomic needed
            if not still:
                self.q[i] = quat_mul(quat_from_rotvec(w_new * dt), self.q[i]).normalized()
            if ti.static(self.sleeping):
                self.asleep[i] = self.asleep_next[i]
        for p in self.proj_x:
            if self.proj_active[p]:
                v_old = self.proj_v[p]
                v_new = v_old + dt * self.proj_force[p] / self.proj_mass[p]
                self.proj_kinetic[p] = 0.5 * self.proj_mass[p] * (0.5 * (v_old + v_new)).norm_sqr()
                self.proj_v[p] = v_new
                self.proj_x[p] += dt * v_new

    @ti.func
    def stage_crush(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        if ti.static(self.crushing):
            for i in self.u:
                if self.crush_pending[i] and self.alive[i]:
                    self.crush_element(i)

    @ti.func
    def crush_element(self, i):
        """Turn element i into Gaudin-Schuhmann debris and dust; its mass is spent exactly:
        the dust share M (x_dust / x_max)^m, then pieces drawn from the piece-count density
        until the rest is used (the last piece takes what remains)."""
        m, x_dust = ti.static(self.crush.distribution_modulus, self.crush.dust_size)
        total = self.mass[i]
        size = self.element_size[i]
        x_max = self.crush_top_size[i]
        dust = total
        if x_max > x_dust:
            dust = total * ti.pow(x_dust / x_max, m)
        budget = total - dust
        xi, vi, wi, qi, ri = self.position(i), self.v[i], self.w[i], self.q[i], self.radius[i]
        k = 0
        while budget > 0.0 and k < MAX_PIECES_PER_ELEMENT:
            u = crushing.hash_uniform(i, k, self.seed)
            x = crushing.piece_size_ti(u, m, x_dust, x_max)
            piece = total * (x / size) ** 3
            if piece >= budget:  # the last piece: what remains, at its own size
                piece = budget
                x = size * ti.pow(budget / total, 1.0 / 3.0)
            budget -= piece
            if x < x_dust:
                dust += piece
            else:
                offset = vec3(crushing.hash_uniform(i, k, self.seed + 1), crushing.hash_uniform(i, k, self.seed + 2),
                              crushing.hash_uniform(i, k, self.seed + 3)) * 2.0 - 1.0
                offset *= 0.7 * ri / ti.max(1.0, offset.norm())  # inside the element's sphere
                spin = wi + 10.0 * (vec3(crushing.hash_uniform(i, k, self.seed + 4),
                                         crushing.hash_uniform(i, k, self.seed + 5),
                                         crushing.hash_uniform(i, k, self.seed + 6)) - 0.5)
                if self.debris.add(xi + offset, vi + wi.cross(offset), qi, spin, x, piece, i) < 0:
                    dust += piece  # pool full: merged into dust, counted as overflow
            k += 1
        dust += budget  # pieces beyond the per-element cap
        ti.atomic_add(self.mass_to_dust[None], dust)
        if ti.static(self.has_dust):
            self.dust.deposit(xi, dust, vi)
        self.alive[i] = 0
        self.crush_pending[i] = 0
        ti.atomic_add(self.crushed_count[None], 1)
        self.drift_exceeded[None] = 1  # drop it from the neighbour lists

    @ti.func
    def stage_debris(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        if ti.static(self.crushing):
            for k in range(self.debris.live_count()):
                if debris_dt > 0.0:
                    self.step_debris(k, debris_dt)

    @ti.func
    def step_debris(self, k, dt):
        d = self.debris
        state = d.state[k]
        awake = state == debrislib.AWAKE
        if state == debrislib.ASLEEP:
            if (k + d.steps[None]) % debrislib.WAKE_CHECK_EVERY == 0:  # nested: `and` evaluates both
                if self.debris_against_bodies(k, False, 0.0, 0.0):
                    awake = True
                    d.state[k] = debrislib.AWAKE
                    d.still[k] = 0
        if awake:
            air = vec3(0.0)
            drag = 0.0
            if ti.static(self.has_dust):
                air = self.dust.velocity_at(d.x[k])
                drag = self.crush.debris_drag
            d.integrate(k, dt, self.gravity[None], air, drag)
            e, mu = self.material.restitution, self.friction[None]
            self.debris_against_bodies(k, True, e, mu)
            if ti.static(self.solver.ground):  # last, so that a push out of a body never sinks it
                if d.x[k][1] < 0.0:
                    d.x[k][1] = 0.0
                    d.bounce(k, vec3(0.0, 1.0, 0.0), vec3(0.0), e, mu)
            d.settle_check(k, self.crush.sleep_speed)
        if k == 0:
            d.steps[None] += 1

    @ti.func
    def debris_against_bodies(self, k, respond: ti.template(), restitution, friction):
        """Whether debris point k is inside a live element or an active projectile; with
        `respond`, also push it out to that body's surface and bounce it."""
        d = self.debris
        touching = False
        for q in range(self.n_projectiles):
            if self.proj_active[q]:
                delta = d.x[k] - self.proj_x[q]
                dist = delta.norm()
                if dist < self.proj_radius[q] and dist > 1e-9:
                    touching = True
                    if ti.static(respond):
                        normal = delta / dist
                        d.x[k] = self.proj_x[q] + normal * self.proj_radius[q]
                        d.bounce(k, normal, self.proj_v[q], restitution, friction)
        reach = self.max_radius + 0.5 * self.skin  # elements sit within skin / 2 of their cell
        p = d.x[k]
        lo, hi = self.cell_of(p - reach), self.cell_of(p + reach)
        for cx, cy, cz in ti.ndrange((lo[0], hi[0] + 1), (lo[1], hi[1] + 1), (lo[2], hi[2] + 1)):
            cell = ti.Vector([cx, cy, cz])
            h = self.bucket_of(cell)
            for s in range(ti.min(self.cell_count[h], self.cell_capacity)):
                j = self.cell_items[h, s]
                if self.alive[j] and (self.grid_cell[j] == cell).all():
                    centre = self.position(j)
                    delta = d.x[k] - centre
                    dist = delta.norm()
                    if dist < self.radius[j] and dist > 1e-9:
                        touching = True
                        if ti.static(respond):
                            normal = delta / dist
                            arm = normal * self.radius[j]
                            d.x[k] = centre + arm
                            d.bounce(k, normal, self.v[j] + self.w[j].cross(arm), restitution, friction)
        return touching

    @ti.kernel
    def substep(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        """One substep in one launch; each stage is a top-level (parallel) loop."""
        self.stage_grid_decide(dt, t, debris_dt)
        self.stage_grid_clear(dt, t, debris_dt)
        self.stage_grid_insert(dt, t, debris_dt)
        self.stage_grid_sort(dt, t, debris_dt)
        self.stage_neighbor_lists(dt, t, debris_dt)
        self.stage_sleep(dt, t, debris_dt)
        self.stage_bonds(dt, t, debris_dt)
        self.stage_element_forces(dt, t, debris_dt)
        self.stage_projectile_forces(dt, t, debris_dt)
        self.stage_integrate(dt, t, debris_dt)
        self.stage_crush(dt, t, debris_dt)
        self.stage_debris(dt, t, debris_dt)

    @property
    def _stage_kernels(self):
        if not hasattr(self, "_stage_kernel_cache"):
            def make(stage):
                @ti.kernel
                def run(dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
                    stage(dt, t, debris_dt)
                return run
            self._stage_kernel_cache = [make(getattr(self, "stage_" + s)) for s in STAGES]
        return self._stage_kernel_cache

    # ------------------------------------------------------------------ diagnostics
    @ti.kernel
    def _reduce(self):
        for k in self.totals:
            self.totals[k] = 0.0
        self.intact_total[None] = 0
        self.alive_total[None] = 0
        self.asleep_total[None] = 0
        for i in self.u:
            self.alive_total[None] += self.alive[i]
            if ti.static(self.sleeping):
                self.asleep_total[None] += self.asleep[i] * (1 - self.kinematic[i])
            self.totals[4] += self.mass[i] * self.alive[i]
            self.totals[0] += self.kinetic[i]
            self.totals[2] += self.contact_energy[i]
            self.totals[3] += self.gravity_energy[i]
        for p in self.proj_x:
            if self.proj_active[p]:
                self.totals[0] += self.proj_kinetic[p]
        for b in range(self.n_bonds):
            self.totals[1] += self.bond_energy[b]
            if self.bond_state[b] == bondlib.INTACT:
                self.intact_total[None] += 1
        if ti.static(self.crushing):
            for k in range(self.debris.live_count()):
                self.totals[5] += self.debris.mass[k]

    def stats(self) -> FrameStats:
        """Totals for the current state: energies are those at the start of the last substep."""
        self._reduce()
        totals = self.totals.to_numpy().astype(np.float64)
        broken = self.broken_count.to_numpy()
        crush = {}
        if self.crush is not None:
            spawned = int(self.debris.count[None])
            crush = dict(elements_crushed=int(self.crushed_count[None]),
                         debris_alive=min(spawned, self.debris.capacity),
                         debris_overflow=int(self.debris.overflow[None]),
                         mass_debris=float(totals[5]), mass_dust=float(self.mass_to_dust[None]))
        return FrameStats(
            t=self.time, elements_alive=int(self.alive_total[None]), bonds_intact=int(self.intact_total[None]),
            elements_asleep=int(self.asleep_total[None]),
            bonds_broken={name: int(broken[k + 1]) for k, name in enumerate(bondlib.MODES)},
            kinetic_energy=float(totals[0]), elastic_energy=float(totals[1] + totals[2]),
            gravity_energy=float(totals[3]), grid_overflow=int(self.grid_overflow[None]),
            mass_elements=float(totals[4]), **crush)

    def break_log(self) -> dict:
        """Logged breaks sorted by (time, bond): bond, mode name, time (s), position (m); with
        `count`, every break so far, and `truncated`, whether the log was too small for them."""
        total = int(self.log_count[None])
        count = min(total, self.log_capacity)
        bond = self.log_bond.to_numpy()[:count]
        time = self.log_time.to_numpy()[:count]
        order = np.lexsort((bond, time))
        return {"bond": bond[order], "mode": [bondlib.MODES[m - 1] for m in self.log_mode.to_numpy()[:count][order]],
                "time": time[order], "position": self.log_position.to_numpy()[:count][order],
                "count": total, "truncated": total > self.log_capacity}

    def state(self) -> dict:
        """Element and projectile state as numpy arrays (one sync; not for the frame loop)."""
        return {"x": self.rest_position.to_numpy() + self.u.to_numpy(), "v": self.v.to_numpy(), "q": self.q.to_numpy(),
                "w": self.w.to_numpy(), "bond_state": self.bond_state.to_numpy()[:self.n_bonds],
                "proj_x": self.proj_x.to_numpy(), "proj_v": self.proj_v.to_numpy(),
                "proj_active": self.proj_active.to_numpy()}
