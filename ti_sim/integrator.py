"""The integrator: one substep as a list of stages, each a top-level (parallel) loop.

`Integrator.stages` is the one list of them, in order; `substep` runs them all in one kernel
launch (the megakernel) and `substep_separate` one launch each (a benchmark baseline). Forces
are gathered per element (no float atomics), and what enters the debris pool and the dust grid
is handed out in element and bond order by serial stages, so a CPU run repeats bit for bit on
any thread count. Stages a scene does not need (sleeping, crushing, dust) compile to nothing.
Loops over one value or a few balls are serial (`ti.loop_config(serialize=True)`): on the CPU
every parallel loop costs 16-22 us of thread-pool dispatch (one or two threads), however
little it does, which is most of a substep on a small world. On one CPU thread, and on a world
of a few hundred elements, every loop is serial (`self.serial`, see dispatch.py).
"""
import taichi as ti

from . import bonds as bondlib
from . import contacts as contactlib
from . import crushing
from .crush_stages import CrushStages
from .dispatch import serial_loops
from .rigid import quat_from_rotvec, quat_mul, vec3

WAKE_ACCELERATION = 0.1
"""m/s^2: a sleeper wakes when the pull of its bonds changes by this much per unit mass. Above
float32 noise of the bond forces (about 0.01 m/s^2 on the wall), and small: an element it
leaves asleep would have moved under 0.5 mm in the default sleep_time."""


@ti.data_oriented
class Integrator(CrushStages):
    """Symplectic Euler over the model's bonds and contacts, on `state`, with the neighbour
    grid, the guards, and optionally a debris pool and a dust grid (its sources). The crushing
    and debris stages are in CrushStages (ti_sim/crush_stages.py)."""

    STAGES = ("decide", "grid_insert", "grid_sort", "lists_and_sleep", "bonds",
              "crack_dust", "element_forces", "projectile_forces", "integrate", "crush_slots",
              "crush", "crush_dust", "debris")
    """The stages of one substep, in order; each is `stage_<name>(dt, t, debris_dt)`."""

    def __init__(self, model, state, grid, guards, crush=None, debris=None, dust=None, seed=0):
        self.model, self.state, self.grid, self.guards = model, state, grid, guards
        self.contacts = contactlib.ContactLaw(model)
        self.crush, self.debris, self.dust, self.seed = crush, debris, dust, seed
        self.crushing, self.has_dust = crush is not None, dust is not None  # ti.static flags
        self.sleeping = hasattr(state, "asleep")
        self.serial = serial_loops(model.n_elements)  # ti.static
        self.serial_debris = serial_loops()            # the pool's loop: not the world's size
        n, nb = model.n_elements, max(model.n_bonds, 1)
        if self.has_dust:
            self.crack_dust = ti.field(ti.f32, nb)  # kg of powder from bond b's crack this substep
            self.cracked = ti.field(ti.i32, ())     # some bond broke this substep
        if self.crushing:
            self.crush_due = ti.field(ti.i32, ())     # some element crushes this substep
            self.crush_pieces = ti.field(ti.i32, n)   # its debris pieces
            self.crush_first = ti.field(ti.i32, n)    # its first debris slot
            self.crush_dust = ti.field(ti.f32, n)     # kg of its mass that becomes dust
        self.stages = tuple(getattr(self, "stage_" + name) for name in self.STAGES)
        self._separate = None

    @ti.kernel
    def substep(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        """One substep in one launch."""
        for stage in ti.static(self.stages):
            stage(dt, t, debris_dt)

    def substep_separate(self, dt, t, debris_dt=0.0):
        """The same stages as `substep`, one kernel launch each (benchmark baseline)."""
        for name in self.STAGES:
            self.run_stage(name, dt, t, debris_dt)

    def run_stage(self, name: str, dt, t, debris_dt=0.0):
        """One stage alone, in its own kernel launch (compiled on first use)."""
        if self._separate is None:
            def launch(stage):
                @ti.kernel
                def run(dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
                    stage(dt, t, debris_dt)
                return run
            self._separate = {n: launch(stage) for n, stage in zip(self.STAGES, self.stages)}
        self._separate[name](dt, t, debris_dt)

    # ------------------------------------------------------------------ helpers
    @ti.func
    def position(self, i):
        return self.grid.position(i)

    @ti.func
    def speed(self, i):
        """Fastest surface speed of element i, m/s."""
        s = self.state
        return ti.max(s.v[i].norm(), s.w[i].norm() * self.model.radius[i])

    @ti.func
    def moving(self, j, threshold):
        return self.state.alive[j] and not self.state.asleep[j] and self.speed(j) > threshold

    @ti.func
    def still(self, i):
        """Asleep this substep (a crushed element is not: its bonds must see it go)."""
        s = 0  # i32, as the fields' `and` is (a bool here made Taichi warn of lost precision)
        if ti.static(self.sleeping):
            s = self.state.alive[i] and self.state.asleep_next[i]
        return s

    @ti.func
    def bond_gather(self, i, force):
        """`force` plus i's bond forces, the sum of its bond torques, and its share of their
        strain energy (summed in bond order: the same run gives the same bits)."""
        m, s = self.model, self.state
        torque, stored = vec3(0.0), 0.0
        for k in range(m.bond_offset[i], m.bond_offset[i + 1]):
            b = m.bond_slot[k]
            stored += 0.5 * s.bond_energy[b]
            if m.bond_pair[b][0] == i:
                force += s.bond_force[b]
                torque += s.bond_torque_i[b]
            else:
                force -= s.bond_force[b]
                torque += s.bond_torque_j[b]
        return force, torque, stored

    @ti.func
    def bonded_intact(self, i, j):
        m = self.model
        found = False
        for k in range(m.bond_offset[i], m.bond_offset[i + 1]):
            b = m.bond_slot[k]
            pair = m.bond_pair[b]
            if (pair[0] == j or pair[1] == j) and self.state.bond_state[b] == bondlib.INTACT:
                found = True
        return found

    @ti.func
    def projectile_margin(self, p, dt):
        """Gap (m) within which element-projectile contacts are evaluated: one that may begin
        within the substep. The element side and the projectile's grid walk both use it."""
        return self.state.proj_v[p].norm() * dt + 0.25 * self.grid.skin

    @ti.func
    def element_projectile_contact(self, i, p, dt):
        """Contact of element i with projectile p over the substep: (force on i, torque on
        i, energy, new slip, new turn)."""
        m, s = self.model, self.state
        force, torque, energy, slip, turn = vec3(0.0), vec3(0.0), 0.0, vec3(0.0), vec3(0.0)
        delta = s.proj_x[p] - self.position(i)
        dist = delta.norm()
        overlap = m.radius[i] + s.proj_radius[p] - dist
        if overlap > -self.projectile_margin(p, dt) and dist > 1e-9:
            force, torque, energy, slip, turn = self.contacts.spheres(
                delta / dist, overlap, m.radius[i], s.proj_radius[p], 1.0 / m.mass[i], 1.0 / s.proj_mass[p],
                m.inv_inertia[i], 0.0, s.v[i], s.proj_v[p], s.w[i], vec3(0.0), s.proj_slip[i, p],
                s.proj_turn[i, p], dt, True)
        return force, torque, energy, slip, turn

    @ti.func
    def stored_springs(self, i, j, half, count):
        """The tangential stretch and the rolling moment element i's contact with j had last
        substep (0 if none)."""
        s = self.state
        slip, turn = vec3(0.0), vec3(0.0)
        for k in range(count):
            if s.contact_partner[i, k, half] == j:
                slip, turn = s.contact_slip[i, k, half], s.contact_turn[i, k, half]
        return slip, turn

    # ------------------------------------------------------------------ the stages
    @ti.func
    def stage_decide(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.guards.freeze()
            self.grid.decide()
            self.state.contact_parity[None] = 1 - self.state.contact_parity[None]

    @ti.func
    def stage_grid_insert(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        self.grid.stage_insert()

    @ti.func
    def stage_grid_sort(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        self.grid.stage_sort()

    @ti.func
    def stage_lists_and_sleep(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        # one loop for two per-element jobs (a parallel task less): element i's Verlet list,
        # then whether it sleeps, which reads that list. asleep_next comes from the state at
        # the substep's start; nothing here writes what another element reads, so the outcome
        # is independent of thread order
        m, s, g = self.model, self.state, self.grid
        ti.loop_config(serialize=self.serial)
        for i in range(self.model.n_elements):
            g.build_list(i)
            if ti.static(self.sleeping):
                threshold = m.sleep_speed[None]
                asleep = 0
                if s.alive[i] and m.kinematic[i]:
                    asleep = 1 if self.speed(i) == 0.0 else 0  # anchored: still; driven: not
                elif s.alive[i] and s.asleep[i]:
                    asleep = 1
                    for k in range(m.bond_offset[i], m.bond_offset[i + 1]):
                        b = m.bond_slot[k]
                        j = m.bond_pair[b][0] + m.bond_pair[b][1] - i
                        if s.bond_state[b] == bondlib.INTACT and self.moving(j, threshold):
                            asleep = 0
                    xi, reach = self.position(i), m.radius[i] + g.skin
                    for n in range(g.neighbor_count[i]):
                        j = g.neighbors[i, n]
                        if self.moving(j, threshold) and (self.position(j) - xi).norm() < reach + m.radius[j]:
                            asleep = 0
                    for p in range(s.proj_in_use[None]):
                        if s.proj_active[p] and (s.proj_x[p] - xi).norm() < reach + s.proj_radius[p]:
                            asleep = 0
                    if not asleep:
                        s.calm_time[i] = 0.0
                elif s.alive[i]:
                    # slow for sleep_time: a steady acceleration above sleep_speed / sleep_time
                    # would have carried it past sleep_speed within that time
                    if self.speed(i) < threshold:
                        s.calm_time[i] += dt
                        if s.calm_time[i] >= ti.static(m.solver.sleep_time):
                            asleep = 1
                    else:
                        s.calm_time[i] = 0.0
                s.asleep_next[i] = asleep

    @ti.func
    def stage_bonds(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        m, s = self.model, self.state
        ti.loop_config(serialize=self.serial)
        for b in range(m.n_bonds):
            i, j = m.bond_pair[b][0], m.bond_pair[b][1]
            if self.still(i) and self.still(j):
                continue  # both at rest: force, torques and energy stay as stored
            force, torque_i, torque_j, energy = vec3(0.0), vec3(0.0), vec3(0.0), 0.0
            if s.bond_state[b] == bondlib.INTACT:
                force, torque_i, torque_j, energy, measures = bondlib.bond_response(
                    s.u[i], s.u[j], m.rest_offset[b], s.q[i], s.q[j], s.v[i], s.v[j],
                    s.w[i], s.w[j], m.attach_i[b], m.attach_j[b],
                    m.rest_length[b], m.stiffness[b], m.damping[b])
                ratio = bondlib.failure_ratios(measures, m.limit[b], m.friction_slope[None])
                mode = 0
                worst = 1.0
                for k in ti.static(range(4)):
                    if ratio[k] > worst:
                        worst = ratio[k]
                        mode = k + 1
                if not m.breakable[None]:
                    mode = 0
                if not (s.alive[i] and s.alive[j]):
                    mode = bondlib.CRUSH
                if mode != 0:
                    if ti.static(self.has_dust):
                        if mode != bondlib.CRUSH:  # powder from the new crack faces (crack_dust)
                            self.crack_dust[b] = self.dust.config.dust_per_joule * energy
                            self.cracked[None] = 1
                    s.bond_state[b] = mode
                    force, torque_i, torque_j, energy = vec3(0.0), vec3(0.0), vec3(0.0), 0.0
                    ti.atomic_add(s.broken_count[mode], 1)
                    slot = ti.atomic_add(s.log_count[None], 1)
                    if slot < s.log_capacity:
                        s.log_bond[slot] = b
                        s.log_mode[slot] = mode
                        s.log_time[slot] = t
                        s.log_position[slot] = 0.5 * (self.position(i) + self.position(j))
            s.bond_force[b] = force
            s.bond_torque_i[b] = torque_i
            s.bond_torque_j[b] = torque_j
            s.bond_energy[b] = energy

    @ti.func
    def stage_crack_dust(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        # serial, in bond order: the grid's float sums then repeat whatever the thread count
        if ti.static(self.has_dust):
            m, s = self.model, self.state
            ti.loop_config(serialize=True)
            for _ in range(1):
                if self.cracked[None]:
                    for b in range(m.n_bonds):
                        if self.crack_dust[b] > 0.0:
                            i, j = m.bond_pair[b][0], m.bond_pair[b][1]
                            self.dust.deposit(0.5 * (self.position(i) + self.position(j)), self.crack_dust[b],
                                              0.5 * (s.v[i] + s.v[j]))
                            self.crack_dust[b] = 0.0
                    self.cracked[None] = 0

    @ti.func
    def stage_element_forces(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        m, s, g = self.model, self.state, self.grid
        ti.loop_config(serialize=self.serial)
        for i in range(self.model.n_elements):
            if ti.static(self.sleeping):
                if self.still(i) and not m.kinematic[i]:
                    # a sleeper wakes at once when the pull of its bonds changes (a neighbour
                    # awake and loading it, however slowly)
                    f_b, t_b, _ = self.bond_gather(i, vec3(0.0))
                    if not s.asleep[i]:  # fell asleep this substep
                        s.sleep_force[i] = f_b
                        s.sleep_torque[i] = t_b
                    elif ti.max((f_b - s.sleep_force[i]).norm() * m.inv_mass[i],
                                (t_b - s.sleep_torque[i]).norm() * m.inv_inertia[i] * m.radius[i]) \
                            > WAKE_ACCELERATION:
                        s.asleep_next[i] = 0
                        s.calm_time[i] = 0.0
            read, write = s.contact_parity[None], 1 - s.contact_parity[None]
            if self.still(i):
                # not integrated this substep: its bonds' stored energy and its contacts stay
                for k in range(s.contact_count[i, read]):
                    s.contact_partner[i, k, write] = s.contact_partner[i, k, read]
                    s.contact_slip[i, k, write] = s.contact_slip[i, k, read]
                    s.contact_turn[i, k, write] = s.contact_turn[i, k, read]
                s.contact_count[i, write] = s.contact_count[i, read]
                continue
            xi, ri = self.position(i), m.radius[i]
            force, torque, stored = self.bond_gather(i, m.mass[i] * m.gravity[None])
            if ti.static(self.crushing):
                if s.alive[i] and not m.kinematic[i] and stored > m.crush_threshold[i]:
                    s.crush_pending[i] = 1
                    self.crush_due[None] = 1  # every writer stores 1: no atomic needed
                    s.crush_top_size[i] = crushing.top_size_ti(
                        stored, m.volume[i], m.element_size[i], self.crush.distribution_modulus,
                        self.crush.finest_size, self.crush.surface_energy)
            energy = 0.0
            old_count, count = s.contact_count[i, read], 0
            for n in range(g.neighbor_count[i]):
                j = g.neighbors[i, n]
                delta = self.position(j) - xi
                dist = delta.norm()
                overlap = ri + m.radius[j] - dist
                # the closing speed is the centres': spin moves the contact points across the
                # normal only; nested tests: Taichi's `and` evaluates every operand, and the
                # bond scan is dear
                if dist > 1e-9 and s.alive[j]:
                    normal = delta / dist
                    if contactlib.may_touch(overlap, (s.v[i] - s.v[j]).dot(normal), dt):
                        if not self.bonded_intact(i, j):
                            old_slip, old_turn = self.stored_springs(i, j, read, old_count)
                            f, tq, e, slip, turn = self.contacts.spheres(
                                normal, overlap, ri, m.radius[j], 1.0 / m.mass[i], 1.0 / m.mass[j], m.inv_inertia[i],
                                m.inv_inertia[j], s.v[i], s.v[j], s.w[i], s.w[j], old_slip, old_turn, dt, False)
                            force += f
                            torque += tq
                            energy += 0.5 * e
                            if slip.norm_sqr() + turn.norm_sqr() > 0.0 and count < s.contact_capacity:
                                s.contact_partner[i, count, write] = j
                                s.contact_slip[i, count, write] = slip
                                s.contact_turn[i, count, write] = turn
                                count += 1
            s.contact_count[i, write] = count
            f, tq, e, slip, turn = self.contacts.ground(xi, s.v[i], s.w[i], ri, 1.0 / m.mass[i], m.inv_inertia[i],
                                                        s.ground_slip[i], s.ground_turn[i], dt)
            s.ground_slip[i] = slip
            s.ground_turn[i] = turn
            force += f
            torque += tq
            energy += e
            for p in range(s.proj_in_use[None]):
                if s.proj_active[p]:
                    f, tq, e, slip, turn = vec3(0.0), vec3(0.0), 0.0, vec3(0.0), vec3(0.0)
                    if s.alive[i] and g.in_grid[i]:
                        f, tq, e, slip, turn = self.element_projectile_contact(i, p, dt)
                    force += f
                    torque += tq
                    energy += e
                    s.proj_slip[i, p] = slip
                    s.proj_turn[i, p] = turn
                    s.proj_pair_force[i, p] = f
            s.force[i] = force
            s.torque[i] = torque
            # a kinematic element is held by the world: its ground overlap stores no energy
            s.contact_energy[i] = energy if not m.kinematic[i] else 0.0

    @ti.func
    def _pushed_by(self, i, p, force):
        return force - self.state.proj_pair_force[i, p]  # the element's own contact, reversed

    @ti.func
    def stage_projectile_forces(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        s, g = self.state, self.grid
        ti.loop_config(serialize=True)  # a few balls at most: not worth a parallel dispatch
        for p in range(s.proj_in_use[None]):
            force = vec3(0.0)
            if s.proj_active[p]:
                force = s.proj_mass[p] * self.model.gravity[None]
                # elements sit within skin / 2 of where they were binned
                reach = s.proj_radius[p] + self.model.max_radius + 0.5 * g.skin + self.projectile_margin(p, dt)
                force = g.walk(s.proj_x[p], reach, self._pushed_by, p, force)
                f, _, _, slip, _ = self.contacts.ground(s.proj_x[p], s.proj_v[p], vec3(0.0), s.proj_radius[p],
                                                        1.0 / s.proj_mass[p], 0.0, s.proj_ground_slip[p],
                                                        vec3(0.0), dt)
                s.proj_ground_slip[p] = slip
                force += f
            s.proj_force[p] = force

    @ti.func
    def stage_integrate(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        # symplectic Euler: v(t+dt) from F(t), then x(t+dt) from v(t+dt); q by the exp map
        m, s = self.model, self.state
        ti.loop_config(serialize=self.serial)
        for i in range(self.model.n_elements):
            v_old, w_old = s.v[i], s.w[i]
            still = self.still(i) and not m.kinematic[i]
            if not s.alive[i] or still:
                v_old, w_old = vec3(0.0), vec3(0.0)
            v_new, w_new = v_old, w_old
            self.guards.check_element(i, v_old, w_old, t)
            if not m.kinematic[i] and s.alive[i] and not still:
                damp = 1.0 / (1.0 + m.global_damping[None] * dt)
                v_new = (v_old + dt * m.inv_mass[i] * s.force[i]) * damp
                w_new = (w_old + dt * m.inv_inertia[i] * s.torque[i]) * damp
            # energies at time t use the average of the half-step velocities around t
            v_mid, w_mid = 0.5 * (v_old + v_new), 0.5 * (w_old + w_new)
            s.kinetic[i] = 0.5 * (m.mass[i] * v_mid.norm_sqr() + m.inertia[i] * w_mid.norm_sqr())
            s.gravity_energy[i] = -m.mass[i] * m.gravity[None].dot(self.position(i)) * s.alive[i]
            s.v[i] = v_new
            s.w[i] = w_new
            s.u[i] += dt * v_new
            self.grid.note_drift(i)
            if not still:
                s.q[i] = quat_mul(quat_from_rotvec(w_new * dt), s.q[i]).normalized()
            if ti.static(self.sleeping):
                s.asleep[i] = s.asleep_next[i]
            if ti.static(self.crushing):
                self.count_crush_pieces(i)
        ti.loop_config(serialize=True)
        for p in range(s.proj_in_use[None]):
            if s.proj_active[p]:
                v_old = s.proj_v[p]
                v_new = v_old + dt * s.proj_force[p] / s.proj_mass[p]
                s.proj_kinetic[p] = 0.5 * s.proj_mass[p] * (0.5 * (v_old + v_new)).norm_sqr()
                s.proj_v[p] = v_new
                s.proj_x[p] += dt * v_new
