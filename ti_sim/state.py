"""The state: everything a substep advances, with `snapshot()` and `restore()`.

Fields (N elements, B bonds, P projectile slots; float32 unless said, SI units):

| field | shape | meaning |
|---|---|---|
| u | (N, 3) | displacement from the rest position, m (position = model.rest_position + u; kept apart so that small motions far from the origin keep float32 precision) |
| v, w | (N, 3) | velocity m/s, angular velocity rad/s |
| q | (N, 4) | orientation quaternion (w, x, y, z), rest frame to world |
| force, torque | (N, 3) | gathered this substep, N and N m |
| alive | (N,) i32 | 0 once crushed: no contacts, not drawn |
| asleep, asleep_next, calm_time, sleep_force, sleep_torque | (N,) | sleeping only: integrated flag, flag decided this substep, s below the sleep speed, bond pull when it fell asleep |
| crush_pending, crush_top_size | (N,) | crushing only: due this substep; x_max of its product, m |
| kinetic, gravity_energy, contact_energy | (N,) | J, at the substep's start |
| bond_state | (B,) i32 | 0 intact, else the break mode (1 tension, 2 shear, 3 bending, 4 twist, 5 crush) |
| bond_force, bond_torque_i, bond_torque_j | (B, 3) | on element i (j gets -force), N and N m |
| bond_energy | (B,) | J |
| proj_x, proj_v | (P, 3) | projectile centre m, velocity m/s |
| proj_radius, proj_mass, proj_active | (P,) | m, kg, i32 (inactive slots have radius 0) |
| proj_in_use | () i32 | slots 0..proj_in_use-1 have held a projectile since the reset: the projectile loops stop there |
| contact_partner, contact_slip, contact_count | (N, C, 2) i32, (N, C, 2, 3), (N, 2) i32 | each element's touching neighbours and the tangential spring's stretch toward each (m, j's contact point from i's), double-buffered: a substep flips `contact_parity`, then reads that half and writes the other |
| contact_turn | (N, C, 2, 3) | the rolling spring's moment on the element in each of those contacts, N m (rolling_friction > 0) |
| ground_slip, ground_turn | (N, 3) | the same against the ground |
| proj_slip, proj_turn, proj_pair_force | (N, P, 3) | against each projectile; the force of that contact on the element this substep, N |
| proj_ground_slip | (P, 3) | a projectile against the ground |
| broken_count | (6,) i32 | breaks by mode |
| log_* | (capacity,) | the break log: bond, mode, time s, position m; log_count breaks so far |

Host-side clocks `time` (s) and `projectiles_used` travel with the snapshot.
"""
import numpy as np
import taichi as ti

from . import bonds as bondlib
from .fields import fields_of, read_fields, write_fields

LOG_FIELDS = ("log_bond", "log_mode", "log_time", "log_position")
CONTACT_FIELDS = ("contact_partner", "contact_slip", "contact_turn")
"""The contact histories. A snapshot keeps only what the next substep reads: the first
contact_count slots of the half it reads (1 - contact_parity, the one the last substep wrote),
packed as 7 words a contact (`contacts`); the other half and the slots past the count are
always written before they are read. The wall's snapshot after its impact: 2.49M words with
both halves in full, of which these fields were 1.34M."""
CONTACT_WORDS = 7   # partner, slip (3), turn (3)


@ti.data_oriented
class State:
    def __init__(self, n, n_bonds, solver, sleeping: bool, crushing: bool):
        f32, i32 = ti.f32, ti.i32
        nb = max(n_bonds, 1)
        self.u = ti.Vector.field(3, f32, n)
        self.v = ti.Vector.field(3, f32, n)
        self.q = ti.Vector.field(4, f32, n)
        self.w = ti.Vector.field(3, f32, n)
        self.force = ti.Vector.field(3, f32, n)
        self.torque = ti.Vector.field(3, f32, n)
        self.alive = ti.field(i32, n)
        if sleeping:
            # `asleep` as integrated last substep, `asleep_next` decided this substep (double-
            # buffered, so the wake test reads every neighbour's state of one instant)
            self.asleep = ti.field(i32, n)
            self.asleep_next = ti.field(i32, n)
            self.calm_time = ti.field(f32, n)
            self.sleep_force = ti.Vector.field(3, f32, n)
            self.sleep_torque = ti.Vector.field(3, f32, n)
        if crushing:
            self.crush_pending = ti.field(i32, n)
            self.crush_top_size = ti.field(f32, n)
            self.crushed_count = ti.field(i32, ())
            self.mass_to_dust = ti.field(f32, ())  # kg from crushed elements and overflow
        self.kinetic = ti.field(f32, n)
        self.gravity_energy = ti.field(f32, n)  # -m g.x
        self.contact_energy = ti.field(f32, n)  # this element's share
        self.bond_state = ti.field(i32, nb)
        self.bond_force = ti.Vector.field(3, f32, nb)
        self.bond_torque_i = ti.Vector.field(3, f32, nb)
        self.bond_torque_j = ti.Vector.field(3, f32, nb)
        self.bond_energy = ti.field(f32, nb)
        p = solver.max_projectiles
        self.n_projectiles = p
        self.proj_x = ti.Vector.field(3, f32, p)
        self.proj_v = ti.Vector.field(3, f32, p)
        self.proj_radius = ti.field(f32, p)
        self.proj_mass = ti.field(f32, p)
        self.proj_active = ti.field(i32, p)
        self.proj_in_use = ti.field(i32, ())
        self.proj_force = ti.Vector.field(3, f32, p)
        self.proj_kinetic = ti.field(f32, p)
        c = solver.neighbor_capacity
        self.contact_capacity = c
        self.contact_partner = ti.field(i32, (n, c, 2))
        self.contact_slip = ti.Vector.field(3, f32, (n, c, 2))
        self.contact_turn = ti.Vector.field(3, f32, (n, c, 2))
        self.contact_count = ti.field(i32, (n, 2))
        self.contact_parity = ti.field(i32, ())
        self.ground_slip = ti.Vector.field(3, f32, n)
        self.ground_turn = ti.Vector.field(3, f32, n)
        self.proj_slip = ti.Vector.field(3, f32, (n, p))
        self.proj_turn = ti.Vector.field(3, f32, (n, p))
        self.proj_pair_force = ti.Vector.field(3, f32, (n, p))
        self.proj_ground_slip = ti.Vector.field(3, f32, p)
        self.broken_count = ti.field(i32, len(bondlib.MODES) + 1)
        cap = solver.break_log_capacity
        self.log_capacity = cap
        self.log_count = ti.field(i32, ())
        self.log_bond = ti.field(i32, cap)
        self.log_mode = ti.field(i32, cap)
        self.log_time = ti.field(f32, cap)
        self.log_position = ti.Vector.field(3, f32, cap)
        self.time = 0.0
        self.projectiles_used = 0
        self._plain_fields = tuple(name for name in fields_of(self) if name not in CONTACT_FIELDS)
        """The fields a snapshot copies as they are (every one but CONTACT_FIELDS)."""

    def snapshot(self) -> dict:
        """A copy of the whole state on the host (numpy arrays, the break log up to its
        count, the contacts the next substep reads (CONTACT_FIELDS) and the clocks)."""
        logged = min(int(self.log_count[None]), self.log_capacity)
        out = read_fields(self, dict.fromkeys(LOG_FIELDS, logged), names=self._plain_fields)
        half, first = self._contact_rows(out)
        out["contacts"] = np.empty(CONTACT_WORDS * int(first[-1]), np.int32)
        self._copy_contacts(out["contacts"], first, half, True)
        out["time"], out["projectiles_used"] = self.time, self.projectiles_used
        return out

    def restore(self, snapshot: dict):
        """Back to a `snapshot()` of this state: the substeps after it are bit for bit those
        of the run it was taken from."""
        write_fields(self, snapshot, names=self._plain_fields)
        half, first = self._contact_rows(snapshot)
        self._copy_contacts(np.ascontiguousarray(snapshot["contacts"]), first, half, False)
        self.time, self.projectiles_used = snapshot["time"], snapshot["projectiles_used"]

    @staticmethod
    def _contact_rows(snapshot):
        """(the half the next substep reads, each element's first packed contact and the end)."""
        half = 1 - int(snapshot["contact_parity"])
        first = np.zeros(len(snapshot["contact_count"]) + 1, np.int32)
        np.cumsum(snapshot["contact_count"][:, half], out=first[1:])
        return half, first

    @ti.kernel
    def _copy_contacts(self, words: ti.types.ndarray(dtype=ti.i32, ndim=1),
                       first: ti.types.ndarray(dtype=ti.i32, ndim=1), half: ti.i32, pack: ti.template()):
        for i in range(self.contact_count.shape[0]):
            for k in range(first[i + 1] - first[i]):
                at = CONTACT_WORDS * (first[i] + k)
                if ti.static(pack):
                    words[at] = self.contact_partner[i, k, half]
                    for c in ti.static(range(3)):
                        words[at + 1 + c] = ti.bit_cast(self.contact_slip[i, k, half][c], ti.i32)
                        words[at + 4 + c] = ti.bit_cast(self.contact_turn[i, k, half][c], ti.i32)
                else:
                    self.contact_partner[i, k, half] = words[at]
                    for c in ti.static(range(3)):
                        self.contact_slip[i, k, half][c] = ti.bit_cast(words[at + 1 + c], ti.f32)
                        self.contact_turn[i, k, half][c] = ti.bit_cast(words[at + 4 + c], ti.f32)

    @ti.func
    def clear(self):
        """All bonds intact, no projectiles, no energies, counters and the log at zero (from
        the top level of World.clear_dynamic's kernel)."""
        for b in self.bond_state:
            self.bond_state[b] = bondlib.INTACT
            self.bond_energy[b] = 0.0
        self.proj_in_use[None] = 0
        for p in self.proj_active:
            self.proj_active[p] = 0
            self.proj_radius[p] = 0.0  # inactive balls are not drawn
            self.proj_kinetic[p] = 0.0
            self.proj_ground_slip[p] = ti.math.vec3(0.0)
        self.contact_parity[None] = 0
        for i in self.kinetic:
            if ti.static(hasattr(self, "asleep")):
                self.asleep[i] = 0
                self.asleep_next[i] = 0
                self.calm_time[i] = 0.0
            self.kinetic[i] = 0.0
            self.contact_energy[i] = 0.0
            self.ground_slip[i] = ti.math.vec3(0.0)
            self.ground_turn[i] = ti.math.vec3(0.0)
            for h in ti.static(range(2)):
                self.contact_count[i, h] = 0
            for p in range(self.n_projectiles):
                self.proj_slip[i, p] = ti.math.vec3(0.0)
                self.proj_turn[i, p] = ti.math.vec3(0.0)
                self.proj_pair_force[i, p] = ti.math.vec3(0.0)
            self.gravity_energy[i] = 0.0
        for k in self.broken_count:
            self.broken_count[k] = 0
        self.log_count[None] = 0
        if ti.static(hasattr(self, "crush_pending")):
            for i in self.crush_pending:
                self.crush_pending[i] = 0
            self.crushed_count[None] = 0
            self.mass_to_dust[None] = 0.0

    @ti.kernel
    def spawn(self, slot: ti.i32, position: ti.math.vec3, velocity: ti.math.vec3, radius: ti.f32,
              mass: ti.f32):
        self.proj_x[slot] = position
        self.proj_v[slot] = velocity
        self.proj_radius[slot] = radius
        self.proj_mass[slot] = mass
        self.proj_active[slot] = 1
        self.proj_in_use[None] = ti.max(self.proj_in_use[None], slot + 1)
        self.proj_force[slot] = ti.math.vec3(0.0)
        self.proj_ground_slip[slot] = ti.math.vec3(0.0)
        for i in self.u:  # a reused slot starts with no contacts
            self.proj_slip[i, slot] = ti.math.vec3(0.0)
            self.proj_turn[i, slot] = ti.math.vec3(0.0)
            self.proj_pair_force[i, slot] = ti.math.vec3(0.0)
