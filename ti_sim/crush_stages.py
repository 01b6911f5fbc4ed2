"""The integrator's stages of the second scale: elements crushed by their stored energy into
Gaudin-Schuhmann debris and dust, and the debris pieces stepped against the ground, the
elements and the projectiles. A base of Integrator (ti_sim/integrator.py), whose fields and
helpers (position, the state, the grid, the pool) these stages use; each compiles to nothing
in a scene without crushing.
"""
import taichi as ti

from . import crushing
from . import debris as debrislib
from .rigid import vec3

MAX_PIECES_PER_ELEMENT = 4096
"""Debris pieces one crushed element may spawn; the rest of its mass goes to dust."""


class CrushStages:
    @ti.func
    def count_crush_pieces(self, i):
        """The debris pieces element i crushes into this substep (from its own data only, so
        the integrate loop does it, element by element, instead of a stage of its own)."""
        s = self.state
        if self.crush_due[None]:
            pieces = 0
            if s.crush_pending[i] and s.alive[i]:
                pieces, _ = self.crush_element(i, False)
            self.crush_pieces[i] = pieces

    @ti.func
    def stage_crush_slots(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        # serial prefix sum in element order: every piece's slot is the same on every run
        if ti.static(self.crushing):
            ti.loop_config(serialize=True)
            for _ in range(1):
                if self.crush_due[None]:
                    first = self.debris.count[None]
                    for i in range(self.model.n_elements):
                        self.crush_first[i] = first
                        first += self.crush_pieces[i]
                    self.debris.count[None] = first

    @ti.func
    def stage_crush(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        if ti.static(self.crushing):
            s = self.state
            ti.loop_config(serialize=self.serial)
            for i in range(self.model.n_elements):
                if self.crush_due[None]:
                    if s.crush_pending[i] and s.alive[i]:
                        _, self.crush_dust[i] = self.crush_element(i, True)
                        s.alive[i] = 0
                        s.crush_pending[i] = 0
                        ti.atomic_add(s.crushed_count[None], 1)
                        self.grid.drift_exceeded[None] = 1  # drop it from the neighbour lists

    @ti.func
    def stage_crush_dust(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        # serial, in element order: the dust ledger and the grid's sources repeat bit for bit
        # (as a one-iteration parallel loop instead, Vulkan skipped it)
        if ti.static(self.crushing):
            s = self.state
            ti.loop_config(serialize=True)
            for _ in range(1):
                if self.crush_due[None]:
                    for i in range(self.model.n_elements):
                        dust = self.crush_dust[i]
                        if dust > 0.0:
                            s.mass_to_dust[None] += dust
                            if ti.static(self.has_dust):
                                self.dust.deposit(self.position(i), dust, s.v[i])
                            self.crush_dust[i] = 0.0
                    self.crush_due[None] = 0

    @ti.func
    def crush_element(self, i, place: ti.template()):
        """Element i as Gaudin-Schuhmann debris and dust: (debris pieces, kg of dust). Its mass
        is spent exactly: the dust share M (x_dust / x_max)^m, then pieces drawn from the
        piece-count density until the rest is used (the last piece takes what remains). The
        draws are keyed by (element, ordinal, seed), so counting (place=False) and placing
        (place=True, from slot crush_first[i]; a piece past the pool's end is dust) agree."""
        m_exp, x_dust = ti.static(self.crush.distribution_modulus, self.crush.dust_size)
        m, s, seed = self.model, self.state, self.seed
        total = m.mass[i]
        size = m.element_size[i]
        x_max = s.crush_top_size[i]
        dust = total
        if x_max > x_dust:
            dust = total * ti.pow(x_dust / x_max, m_exp)
        budget = total - dust
        xi, vi, wi, qi, ri = self.position(i), s.v[i], s.w[i], s.q[i], m.radius[i]
        k, pieces = 0, 0
        while budget > 0.0 and k < MAX_PIECES_PER_ELEMENT:
            u = crushing.hash_uniform(i, k, seed)
            x = crushing.piece_size_ti(u, m_exp, x_dust, x_max)
            piece = total * (x / size) ** 3
            if piece >= budget:  # the last piece: what remains, at its own size
                piece = budget
                x = size * ti.pow(budget / total, 1.0 / 3.0)
            budget -= piece
            if x < x_dust:
                dust += piece
            else:
                if ti.static(place):
                    offset = vec3(crushing.hash_uniform(i, k, seed + 1), crushing.hash_uniform(i, k, seed + 2),
                                  crushing.hash_uniform(i, k, seed + 3)) * 2.0 - 1.0
                    offset *= 0.7 * ri / ti.max(1.0, offset.norm())  # inside the element's sphere
                    spin = wi + 10.0 * (vec3(crushing.hash_uniform(i, k, seed + 4),
                                             crushing.hash_uniform(i, k, seed + 5),
                                             crushing.hash_uniform(i, k, seed + 6)) - 0.5)
                    if not self.debris.put(self.crush_first[i] + pieces, xi + offset, vi + wi.cross(offset), qi,
                                           spin, x, piece, i):
                        dust += piece  # pool full: merged into dust, counted as overflow
                pieces += 1
            k += 1
        dust += budget  # pieces beyond the per-element cap
        return pieces, dust

    @ti.func
    def stage_debris(self, dt: ti.f32, t: ti.f32, debris_dt: ti.f32):
        if ti.static(self.crushing):
            ti.loop_config(serialize=self.serial_debris)
            for k in range(self.debris.live_count()):
                if debris_dt > 0.0:
                    self.step_debris(k, debris_dt)
            ti.loop_config(serialize=True)
            for _ in range(1):  # after every piece has read it: the wake-check phase
                if debris_dt > 0.0 and self.debris.live_count() > 0:
                    self.debris.steps[None] += 1

    @ti.func
    def step_debris(self, k, dt):
        d = self.debris
        state = d.state[k]
        awake = state == debrislib.AWAKE
        if state == debrislib.ASLEEP:
            if (k + d.steps[None]) % debrislib.WAKE_CHECK_EVERY == 0:  # nested: `and` evaluates both
                if self.debris_against_bodies(k, False):
                    awake = True
                    d.state[k] = debrislib.AWAKE
                    d.still[k] = 0
        if awake:
            air = vec3(0.0)
            drag = 0.0
            if ti.static(self.has_dust):
                air = self.dust.velocity_at(d.x[k])
                drag = self.crush.debris_drag
            d.integrate(k, dt, self.model.gravity[None], air, drag)
            self.debris_against_bodies(k, True)
            if ti.static(self.model.solver.ground):  # last, so that a push out of a body never sinks it
                if d.x[k][1] < 0.0:
                    d.x[k][1] = 0.0
                    d.bounce(k, vec3(0.0, 1.0, 0.0), vec3(0.0), self.model.restitution[None],
                             self.model.friction[None])
            d.settle_check(k, self.crush.sleep_speed)

    @ti.func
    def _debris_touch(self, j, k, touching):
        return self._debris_in_element(j, k, touching, False)

    @ti.func
    def _debris_bounce(self, j, k, touching):
        return self._debris_in_element(j, k, touching, True)

    @ti.func
    def _debris_in_element(self, j, k, touching, respond: ti.template()):
        d, s = self.debris, self.state
        if s.alive[j]:
            centre = self.position(j)
            delta = d.x[k] - centre
            dist = delta.norm()
            if dist < self.model.radius[j] and dist > 1e-9:
                touching = True
                if ti.static(respond):
                    normal = delta / dist
                    arm = normal * self.model.radius[j]
                    d.x[k] = centre + arm
                    d.bounce(k, normal, s.v[j] + s.w[j].cross(arm), self.model.restitution[None],
                             self.model.friction[None])
        return touching

    @ti.func
    def debris_against_bodies(self, k, respond: ti.template()):
        """Whether debris point k is inside a live element or an active projectile; with
        `respond`, also push it out to that body's surface and bounce it."""
        d, s = self.debris, self.state
        touching = False
        for q in range(s.proj_in_use[None]):
            if s.proj_active[q]:
                delta = d.x[k] - s.proj_x[q]
                dist = delta.norm()
                if dist < s.proj_radius[q] and dist > 1e-9:
                    touching = True
                    if ti.static(respond):
                        normal = delta / dist
                        d.x[k] = s.proj_x[q] + normal * s.proj_radius[q]
                        d.bounce(k, normal, s.proj_v[q], self.model.restitution[None], self.model.friction[None])
        reach = self.model.max_radius + 0.5 * self.grid.skin  # elements sit within skin / 2 of their cell
        if ti.static(respond):
            touching = self.grid.walk(d.x[k], reach, self._debris_bounce, k, touching)
        else:
            touching = self.grid.walk(d.x[k], reach, self._debris_touch, k, touching)
        return touching
