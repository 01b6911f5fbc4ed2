"""The guards: the NaN check and the energy check that stop a diverging run with one sentence,
and the one reduction behind both and behind World.stats.

`reduce()` fills two fields in one launch: `totals` (f32: kinetic, bond, contact and gravity
energy in J, mass in live elements and in debris in kg, the balls' gravitational energy in J)
and `counts` (i32, indices in COUNTS), so a frame's figures, and the energy guard's total,
cost one kernel and two reads.
"""
import numpy as np
import taichi as ti

from . import bonds as bondlib
from .config import SimulationError
from .fields import read_fields

NONE_BAD = 2 ** 31 - 1
"""first_nonfinite's "no index" sentinel."""

ENERGY_GUARD = 2.0
"""A frame ending with its energy grown by more than (ENERGY_GUARD - 1) times the energy the
scene was given (its state after the first substep since a reset, plus every ball thrown
since; at least the energy of lifting the object by one element radius) stops the run: a
divergence that stays finite. The violent inputs of bench stress peak at 0.96 of the budget."""

REDUCE_BLOCK = 256
"""Elements (bonds, debris pieces) one thread sums in the fixed-order reduction."""

TOTALS = ("kinetic", "bond", "contact", "gravity", "mass_elements", "mass_debris", "ball_potential")
COUNTS = ("alive", "asleep", "intact", "grid_overflow", "crushed", "debris_spawned",
          "debris_overflow") + tuple("broken_" + m for m in bondlib.MODES)


@ti.func
def finite(v):
    """True when no component is inf or NaN: tested on the exponent bits, which fast-math
    compilation cannot fold away as it may `x == x`."""
    ok = True
    for c in ti.static(range(v.n)):
        if ti.bit_cast(v[c], ti.i32) & 0x7F800000 == 0x7F800000:
            ok = False
    return ok


@ti.data_oriented
class Guards:
    """first_nonfinite (3,) i32: the lowest element whose state entered a substep non-finite,
    in the first substep that had one (frozen after it, so that it names the origin and not
    the spread), then the lowest bad projectile and debris index (found by check_finite)."""

    def __init__(self, model, state, grid, debris=None):
        self.model, self.state, self.grid, self.debris = model, state, grid, debris
        self.sleeping = hasattr(state, "asleep")
        self.crushing = debris is not None  # ti.static flags
        self.first_nonfinite = ti.field(ti.i32, 3)
        self.nonfinite_frozen = ti.field(ti.i32, ())
        self.nonfinite_time = ti.field(ti.f32, ())
        self.totals = ti.field(ti.f32, len(TOTALS))
        self.counts = ti.field(ti.i32, len(COUNTS))
        blocks = lambda count: max(1, -(-count // REDUCE_BLOCK))  # noqa: E731
        self.element_part = ti.Vector.field(4, ti.f32, blocks(model.n_elements))
        self.bond_part = ti.field(ti.f32, blocks(model.n_bonds))
        if debris is not None:
            self.debris_part = ti.field(ti.f32, blocks(debris.capacity))
        self.energy_budget = None  # J; set after the first substep since a reset
        self.driven = False

    @ti.func
    def clear(self):
        for k in self.first_nonfinite:
            self.first_nonfinite[k] = NONE_BAD
        self.nonfinite_frozen[None] = 0
        self.nonfinite_time[None] = -1.0

    # ------------------------------------------------------------------ in the substep
    @ti.func
    def freeze(self):
        """Serial, at a substep's start: keep the first bad element's index from now on."""
        if self.first_nonfinite[0] != NONE_BAD:
            self.nonfinite_frozen[None] = 1

    @ti.func
    def check_element(self, i, v, w, t):
        """Record element i if it enters this substep (velocities v, w) non-finite."""
        s = self.state
        if s.alive[i] and not self.nonfinite_frozen[None] and not (
                finite(s.u[i]) and finite(v) and finite(s.q[i]) and finite(w)):
            ti.atomic_min(self.first_nonfinite[0], i)
            self.nonfinite_time[None] = t

    # ------------------------------------------------------------------ the reduction
    @ti.kernel
    def reduce(self):
        """Totals and counts of the current state. Float sums run in a fixed order (blocks of
        REDUCE_BLOCK in index order, each summed by one thread, then the blocks in order), so
        the figures repeat bit for bit whatever the thread count; counts are integers."""
        s, m = self.state, self.model
        for k in self.counts:
            self.counts[k] = 0
        n, nb = ti.static(m.n_elements, m.n_bonds)
        for blk in range((n + REDUCE_BLOCK - 1) // REDUCE_BLOCK):
            part = ti.math.vec4(0.0)  # kinetic, contact, gravity energy, live mass
            alive, asleep = 0, 0
            for i in range(blk * REDUCE_BLOCK, ti.min(n, (blk + 1) * REDUCE_BLOCK)):
                alive += s.alive[i]
                if ti.static(self.sleeping):
                    asleep += s.asleep[i] * (1 - m.kinematic[i])
                part += ti.math.vec4(s.kinetic[i], s.contact_energy[i], s.gravity_energy[i], m.mass[i] * s.alive[i])
            self.element_part[blk] = part
            ti.atomic_add(self.counts[0], alive)
            ti.atomic_add(self.counts[1], asleep)
        for blk in range((nb + REDUCE_BLOCK - 1) // REDUCE_BLOCK):
            energy, intact = 0.0, 0
            for b in range(blk * REDUCE_BLOCK, ti.min(nb, (blk + 1) * REDUCE_BLOCK)):
                energy += s.bond_energy[b]
                intact += 1 if s.bond_state[b] == bondlib.INTACT else 0
            self.bond_part[blk] = energy
            ti.atomic_add(self.counts[2], intact)
        if ti.static(self.crushing):
            for blk in range((self.debris.live_count() + REDUCE_BLOCK - 1) // REDUCE_BLOCK):
                mass = 0.0
                for k in range(blk * REDUCE_BLOCK, ti.min(self.debris.live_count(), (blk + 1) * REDUCE_BLOCK)):
                    mass += self.debris.mass[k]
                self.debris_part[blk] = mass
        ti.loop_config(serialize=True)
        for _ in range(1):  # serial: the blocks in order
            part = ti.math.vec4(0.0)
            for blk in range((n + REDUCE_BLOCK - 1) // REDUCE_BLOCK):
                part += self.element_part[blk]
            kinetic, lift = part[0], 0.0
            for p in range(s.proj_in_use[None]):
                if s.proj_active[p]:
                    kinetic += s.proj_kinetic[p]
                    lift -= s.proj_mass[p] * m.gravity[None].dot(s.proj_x[p])
            bond = 0.0
            for blk in range((nb + REDUCE_BLOCK - 1) // REDUCE_BLOCK):
                bond += self.bond_part[blk]
            self.totals[0], self.totals[1], self.totals[2], self.totals[3] = kinetic, bond, part[1], part[2]
            self.totals[4] = part[3]
            self.totals[5] = 0.0
            self.totals[6] = lift
            self.counts[3] = self.grid.overflow[None]
            for k in ti.static(range(len(bondlib.MODES))):
                self.counts[7 + k] = s.broken_count[k + 1]
            if ti.static(self.crushing):
                debris = 0.0
                for blk in range((self.debris.live_count() + REDUCE_BLOCK - 1) // REDUCE_BLOCK):
                    debris += self.debris_part[blk]
                self.totals[5] = debris
                self.counts[4] = s.crushed_count[None]
                self.counts[5] = self.debris.count[None]
                self.counts[6] = self.debris.overflow()

    def read(self) -> tuple[dict, dict]:
        """(totals, counts) by name, after `reduce()`."""
        now = read_fields(self, names=("totals", "counts"))
        totals, counts = now["totals"].astype(np.float64), now["counts"]
        return dict(zip(TOTALS, map(float, totals))), dict(zip(COUNTS, map(int, counts)))

    # ------------------------------------------------------------------ host checks
    def check_finite(self, time: float, dt_limit: float):
        """Raise SimulationError naming the first element (then projectile, debris piece) whose
        state is not finite; one small kernel and one read, so a NaN is caught in the frame
        that made it instead of spreading through the contacts into every element."""
        self._find_nonfinite()
        bad = self.first_nonfinite.to_numpy()
        s = self.state
        if bad[0] < NONE_BAD:
            i = int(bad[0])
            when = float(self.nonfinite_time[None])  # the substep that found it, if one did
            when = time if when < 0.0 else when
            values = {name: getattr(s, name)[i] for name in ("u", "v", "q", "w")}
            which = [n for n, value in values.items() if not np.all(np.isfinite(value.to_numpy()))]
            names = {"u": "position", "v": "velocity", "q": "orientation", "w": "angular velocity"}
            rest = np.round(self.model.rest_position[i].to_numpy(), 3).tolist()
            raise SimulationError(
                f"element {i} (rest position {rest} m) has a non-finite "
                f"{', '.join(names[n] for n in which) or 'state'} at t = {when:.4f} s: the "
                f"step diverged (a violent input or a dt above the stable {dt_limit:.3g} s).")
        if bad[1] < NONE_BAD:
            raise SimulationError(f"projectile {int(bad[1])} has a non-finite position or velocity at "
                                  f"t = {time:.4f} s.")
        if bad[2] < NONE_BAD:
            raise SimulationError(f"debris piece {int(bad[2])} has a non-finite position or velocity "
                                  f"at t = {time:.4f} s.")

    @ti.kernel
    def _find_nonfinite(self):
        s = self.state
        self.first_nonfinite[1] = NONE_BAD
        self.first_nonfinite[2] = NONE_BAD
        recorded = self.first_nonfinite[0] != NONE_BAD  # by a substep: keep the origin
        for i in s.u:
            if not recorded and s.alive[i] and not (finite(s.u[i]) and finite(s.v[i]) and finite(s.q[i])
                                                    and finite(s.w[i])):
                ti.atomic_min(self.first_nonfinite[0], i)
        for p in s.proj_x:
            if s.proj_active[p] and not (finite(s.proj_x[p]) and finite(s.proj_v[p])):
                ti.atomic_min(self.first_nonfinite[1], p)
        if ti.static(self.crushing):
            for k in range(self.debris.live_count()):
                if not (finite(self.debris.x[k]) and finite(self.debris.v[k])):
                    ti.atomic_min(self.first_nonfinite[2], k)

    def applies(self) -> bool:
        """Whether the energy bound applies: not while a kinematic element is driven (it does
        work) or damping relaxes the object."""
        return not self.driven and self.model.damping_rate == 0.0

    def check_energy(self, energy: float, time: float, dt_limit: float):
        """Raise SimulationError when `energy` (J, the frame's total) grew past the budget (see
        ENERGY_GUARD): a divergence that has not reached inf yet; names the fastest element."""
        m = self.model
        scale = max(abs(self.energy_budget), m.total_mass * max(float(np.linalg.norm(
            m.gravity[None].to_numpy())), 1.0) * m.max_radius)
        if energy - self.energy_budget > (ENERGY_GUARD - 1.0) * scale:
            speed = np.linalg.norm(self.state.v.to_numpy(), axis=1) * self.state.alive.to_numpy()
            i = int(np.argmax(speed))
            rest = np.round(m.rest_position[i].to_numpy(), 3).tolist()
            raise SimulationError(
                f"element {i} (rest position {rest} m) moves at {speed[i]:.3g} m/s: the total energy "
                f"{energy:.3g} J has grown past {ENERGY_GUARD:g} times what the scene was given "
                f"({self.energy_budget:.3g} J) by t = {time:.4f} s, so the step diverged (a violent "
                f"input or a dt above the stable {dt_limit:.3g} s).")
