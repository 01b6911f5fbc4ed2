"""The contact law: force between an element and another sphere, a projectile or the ground.

Normal: a linear spring-dashpot, F_n = k delta + eta delta' (delta the overlap). Three choices
make its restitution e independent of the step (bench accuracy, tests/test_contacts.py):
- **Contacts span CONTACT_SUBSTEPS substeps or more.** The stiffness is k = min(pi/2 E r_eff,
  m_eff (H_MAX / dt_max)^2): a pair stiffer than that is softened until its half period pi /
  omega covers CONTACT_SUBSTEPS of the solver's substep.
- **The force acts only while the surfaces overlap within the substep.** The overlap is
  taken linear in time over the substep, delta + delta' s; the impulse is the integral of
  k delta(s) + eta delta' over the part with delta(s) > 0, so a contact that begins or ends
  inside a substep gets the fraction it is owed (without it e scatters by 10-40% with the
  phase at which the contact starts).
- **The damping ratio is calibrated on the discrete law.** zeta(e, h = omega dt) is the root of
  e = the rebound of this very update (symplectic Euler with the interval above) for an
  isolated pair, tabulated once (`damping_table`). The continuous zeta = -ln e / sqrt(pi^2 +
  ln^2 e) is right only as omega dt -> 0; at 4-5 substeps a contact it gave 0.125 for 0.2.
The normal force is clamped at zero (a contact pushes, never pulls; the damper's tensile tail
at separation would otherwise add friction impulse that the rigid-body solution has not), and
the table is calibrated for the clamped law.

Tangential (Cundall & Strack 1979): a linear spring of stiffness TANGENTIAL_STIFFNESS_RATIO k
on the accumulated slip of the contact points, kept in the tangent plane, with a dashpot at
TANGENTIAL_DAMPING_RATIO of the critical damping of a solid sphere's tangential mass (2/7 of
m_eff); when |F_t| exceeds mu F_n the contact slides at the Coulomb limit and the spring is
reset to carry it. With 2/7 the tangential period equals the normal one; critically damped, a
stuck contact ends with its slip reversed by (1 - omega T) e^(-omega T) (omega T = pi /
sqrt(1 - zeta^2), the contact's duration), 9% at e = 0.5, so v_t' falls 3.6% under the rigid
body's 5/7 (the compliance Maw, Barber & Fawcett 1976 and Chung & Ooi 2011 describe).

`material.contact_law = "hertz"` replaces the normal law by Hertz-Mindlin (hertz_normal), at
the material's own stiffness; the tangential spring then takes Mindlin's stiffness.

Rolling and twisting resistance (`material.rolling_friction`, 0 by default): an elastic-plastic
spring on the relative rotation of the two bodies (ContactLaw.rolling_spring).
"""
import functools
import math
import os

import numpy as np
import taichi as ti

vec3 = ti.math.vec3

CONTACT_STIFFNESS_FACTOR = 0.5 * math.pi
"""k_cn = factor * E * r_eff: a bar of the sphere's cross-section pi r^2 over its diameter,
with r_eff = 2 r_i r_j / (r_i + r_j) (2 r_i against a rigid plane)."""

GROUND_RADIUS = 1.0e6
"""Radius standing in for the rigid ground in r_eff = 2 r_i r_j / (r_i + r_j) (-> 2 r_i)."""

CONTACT_SUBSTEPS = 10
"""Fewest substeps a contact lasts at the solver's substep dt_max (stiffer pairs are softened):
at 10 the rebound is within 1.5% of e for e from 0.05 to 1, whatever the phase at which the
contact starts; at 4-5 (the materials' own stiffness on the wall) it scatters by 5-14%."""

H_MAX = math.pi / CONTACT_SUBSTEPS
"""omega dt of a contact softened to CONTACT_SUBSTEPS substeps."""

TANGENTIAL_STIFFNESS_RATIO = 2.0 / 7.0
"""k_t / k_n: the tangential mode of a solid sphere (mass 2/7 m) then has the normal period."""

TANGENTIAL_DAMPING_RATIO = 1.0
"""Tangential dashpot as a fraction of critical (on 2/7 m_eff): the fastest a stuck contact's
slip dies without ringing. More (1.5) brought 5/7 closer in the rolling branch, but summed
over an element's several contacts it made the slip chatter at the solver's step (the wall's
impact then strayed 3e-4 m from a run at dt/8, against 9e-5 at critical)."""

TABLE_H = 32      # h samples over [0, 2 H_MAX] (a substep up to twice dt_max stays tabulated)
_TABLE_E = 32      # restitution samples, uniform in ln e over [E_MIN, 1]
E_MIN = 0.01
"""Smallest tabulated restitution; below it the table's end is used."""


def _rebound(zeta, h, phase, steps=2000):
    """Rebound speed of an isolated pair under the discrete law of ContactLaw.spheres (k = m =
    1, dt = h, incoming at 1, the first contact a fraction `phase` into a substep), for numpy
    arrays of one shape."""
    dt = h
    v = -np.ones_like(h)
    gap = (phase + 1.0) * dt
    inside = np.zeros(h.shape, bool)
    done = np.zeros(h.shape, bool)
    out = np.zeros_like(h)
    for _ in range(steps):
        overlap, rate = -gap, -v
        safe = np.where(rate != 0.0, rate, 1.0)
        start = np.where(overlap > 0.0, 0.0, np.where(rate > 0.0, np.minimum(dt, -overlap / safe), dt))
        end = np.where((rate < 0.0) & (overlap > 0.0), np.minimum(dt, overlap / -safe), dt)
        end = np.where((overlap <= 0.0) & (rate <= 0.0), 0.0, end)
        span = np.maximum(end - start, 0.0)
        push = (overlap * span + 0.5 * rate * (end * end - start * start) + 2.0 * zeta * rate * span) / dt
        push = np.maximum(push, 0.0)  # contacts push, never pull
        v = np.where(done, v, v + dt * push)
        gap = np.where(done, gap, gap + dt * v)
        inside |= gap < 0.0
        finished = inside & (((gap > 0.0) & (v > 0.0)) | ~np.isfinite(v) | (np.abs(v) > 10.0)) & ~done
        out = np.where(finished, np.where(np.abs(v) < 10.0, v, 0.0), out)  # unstable: no rebound
        done |= finished
        if done.all():
            break
    return out


@functools.lru_cache(maxsize=None)
def damping_table():
    """(ln e samples, h samples, zeta[e, h]), computed once and kept in the cache folder."""
    from .cache import CACHE_DIR, cached
    key = ("contact damping table", 2, CONTACT_SUBSTEPS, _TABLE_E, TABLE_H, E_MIN)
    table = cached(os.path.join(CACHE_DIR, "contacts"), key, lambda: dict(zip(("log_e", "h", "zeta"), _calibrate())))
    return table["log_e"], table["h"], table["zeta"]


def _calibrate():
    """(ln e samples, h samples, zeta[e, h]): the damping ratio that gives restitution e to a
    pair with omega dt = h under the discrete law, averaged over three entry phases (the
    phase scatter left is in CONTACT_SUBSTEPS), by bisection: a few seconds."""
    log_e = np.linspace(math.log(E_MIN), 0.0, _TABLE_E)
    h = np.linspace(0.0, 2.0 * H_MAX, TABLE_H)
    h[0] = 0.02  # (150 substeps a contact) stands for the smaller h
    phases = np.array([0.25, 0.5, 0.75])
    E, H, P = np.meshgrid(np.exp(log_e), h, phases, indexing="ij")
    lo, hi = -0.5 * H, np.minimum(4.0, 0.9 / H)  # 2 zeta h < 2: the explicit damper stays stable
    for _ in range(22):
        mid = 0.5 * (lo + hi)
        rebound = _rebound(mid, H, P).mean(axis=2, keepdims=True)
        above = np.broadcast_to(rebound > E[:, :, :1], H.shape)
        lo, hi = np.where(above, mid, lo), np.where(above, hi, mid)
    zeta = 0.5 * (lo + hi)[:, :, 0]
    return log_e, h, zeta


def damping_row(restitution: float) -> np.ndarray:
    """zeta over the table's h samples for one restitution (interpolated in ln e), float32."""
    log_e, _, zeta = damping_table()
    x = math.log(max(restitution, E_MIN))
    return np.array([np.interp(x, log_e, zeta[:, k]) for k in range(zeta.shape[1])], np.float32)


def _hertz_rebound(gamma, dt=2e-3):
    """Rebound speed of the clamped damped Hertz oscillator x'' = -max(x^1.5 + gamma x^0.25 x',
    0) met at x' = 1 (every Hertz impact scales to it, so e depends on gamma alone), RK4, for
    a numpy array of gamma."""
    def pull(x, v):
        xp = np.maximum(x, 0.0)
        return -np.maximum(xp ** 1.5 + gamma * xp ** 0.25 * v, 0.0) * (x > 0.0)
    x, v = np.full(gamma.shape, 1e-9), np.ones_like(gamma)
    done, out = np.zeros(gamma.shape, bool), np.zeros_like(gamma)
    for _ in range(100000):
        a1, x1 = pull(x, v), v
        a2, x2 = pull(x + 0.5 * dt * x1, v + 0.5 * dt * a1), v + 0.5 * dt * a1
        a3, x3 = pull(x + 0.5 * dt * x2, v + 0.5 * dt * a2), v + 0.5 * dt * a2
        a4, x4 = pull(x + dt * x3, v + dt * a3), v + dt * a3
        x = np.where(done, x, x + dt / 6.0 * (x1 + 2 * x2 + 2 * x3 + x4))
        v = np.where(done, v, v + dt / 6.0 * (a1 + 2 * a2 + 2 * a3 + a4))
        finished = (x <= 0.0) & ~done
        out = np.where(finished, -v, out)
        done |= finished
        if done.all():
            break
    return out


HERTZ_DAMPING = 2.0 * math.sqrt(5.0 / 6.0)
"""The damper of hertz_normal is HERTZ_DAMPING beta sqrt(S m*) (Tsuji's form, as EDEM has it)."""


@functools.lru_cache(maxsize=None)
def _hertz_table():
    """(beta samples, rebound at each), computed once (seconds) and kept in the cache folder."""
    from .cache import CACHE_DIR, cached

    def build():
        beta = np.linspace(0.0, 8.0, 161)
        # c delta^(1/4) delta' with c = HERTZ_DAMPING beta sqrt(2 E* sqrt(R*) m*) is gamma
        # sqrt(m* K), K = 4/3 E* sqrt(R*), in the scaled oscillator: gamma = HERTZ_DAMPING beta sqrt(1.5)
        return {"beta": beta, "rebound": _hertz_rebound(HERTZ_DAMPING * math.sqrt(1.5) * beta)}
    table = cached(os.path.join(CACHE_DIR, "contacts"), ("hertz damping table", 1, 161, 8.0), build)
    return table["beta"], table["rebound"]


def hertz_beta(restitution: float) -> float:
    """beta of hertz_normal's damper that gives `restitution`, by the clamped law's own rebound
    (Tsuji's beta = -ln e / sqrt(ln^2 e + pi^2) holds only for a linear spring: with it a Hertz
    contact meant for e = 0.1 rebounds at 0.25). Below the table's least e (0.02), its end."""
    beta, rebound = _hertz_table()
    return float(np.interp(-restitution, -rebound, beta))


@ti.func
def may_touch(overlap, closing, dt):
    """Whether a pair overlapping by `overlap` m and closing at `closing` m/s along the normal
    touches within the substep: the pairs ContactLaw.spheres is worth calling for."""
    return overlap + ti.max(closing, 0.0) * dt > 0.0


@ti.func
def contact_stiffness(youngs_modulus, r_eff):
    """Normal contact stiffness of the material, N/m, for an effective radius r_eff in m."""
    return CONTACT_STIFFNESS_FACTOR * youngs_modulus * r_eff


@ti.func
def effective_radius(r_i, r_j):
    return 2.0 * r_i * r_j / (r_i + r_j)


@ti.data_oriented
class ContactLaw:
    """The law with the model's run-time parameters (E, restitution through the damping row,
    friction, the softening frequency), for every pair of spheres the integrator meets."""

    def __init__(self, model):
        self.model = model
        self.hertz = model.material.contact_law == "hertz"  # selects the normal law at compile time
        self.h_step = 2.0 * H_MAX / (TABLE_H - 1)

    @ti.func
    def damping_ratio(self, h):
        m = self.model
        x = ti.min(h / self.h_step, TABLE_H - 1.001)
        k = ti.cast(ti.floor(x), ti.i32)
        f = x - k
        return (1.0 - f) * m.contact_zeta_row[k] + f * m.contact_zeta_row[k + 1]

    @ti.func
    def spheres(self, normal, overlap, r_i, r_j, inv_mass_i, inv_mass_j, inv_inertia_i, inv_inertia_j,
                v_i, v_j, w_i, w_j, slip, turn, dt, rigid: ti.template()):
        """(force on i, torque on i, stored energy, new slip, new turn) of sphere i against
        sphere j over a substep dt; `normal` from i toward j, overlap > 0 when they
        interpenetrate (a contact about to begin within the substep counts), inv_mass_j =
        inv_inertia_j = 0 for an immovable body, rigid: j does not deform (the ground, a ball).
        `slip` is the tangential spring's stretch (j's contact point relative to i's, m), `turn`
        the rolling spring's moment on i (N m)."""
        m = self.model
        m_eff = 1.0 / (inv_mass_i + inv_mass_j)
        arm_i = normal * (r_i - 0.5 * ti.max(overlap, 0.0))
        arm_j = -normal * (r_j - 0.5 * ti.max(overlap, 0.0))
        relative = (v_j + w_j.cross(arm_j)) - (v_i + w_i.cross(arm_i))
        v_normal = relative.dot(normal)
        push, span, k_t, eta_t, stored = 0.0, 0.0, 0.0, 0.0, 0.0
        if ti.static(self.hertz):
            push, span, k_t, eta_t, stored = self.hertz_normal(overlap, -v_normal, r_i, r_j, m_eff, rigid)
        else:
            push, span, k_t, eta_t, stored = self.linear_normal(overlap, -v_normal, r_i, r_j, m_eff, dt)
        force, torque, energy, new_slip, new_turn = vec3(0.0), vec3(0.0), 0.0, vec3(0.0), vec3(0.0)
        if span > 0.0:
            v_tangent = relative - v_normal * normal
            # the stored stretch, turned into the current tangent plane at its length
            length = slip.norm()
            new_slip = slip - slip.dot(normal) * normal
            new_norm = new_slip.norm()
            if new_norm > 1e-20:
                new_slip *= length / new_norm
            new_slip += v_tangent * (span * dt)
            f_tangent = (k_t * new_slip + eta_t * v_tangent) * span
            cap = m.friction[None] * push
            t_norm = f_tangent.norm()
            if t_norm > cap:
                f_tangent *= cap / t_norm
                new_slip = f_tangent / (k_t * span)  # sliding: the spring carries the Coulomb force
            force = -push * normal + f_tangent
            couple, new_turn, turn_energy = self.rolling_spring(
                normal, r_i, r_j, w_i - w_j, push, span, k_t, inv_inertia_i + inv_inertia_j, turn, dt)
            torque = arm_i.cross(f_tangent) + couple
            energy = stored + 0.5 * k_t * new_slip.norm_sqr() + turn_energy
        return force, torque, energy, new_slip, new_turn

    @ti.func
    def rolling_spring(self, normal, r_i, r_j, relative, push, span, k_t, inv_inertia_sum, turn, dt):
        """Rolling and twisting resistance on i (j gets its opposite): (couple, new turn, its
        energy). An elastic-plastic spring on the relative rotation `relative` = w_i - w_j (type
        C of Ai, Chen, Rotter & Ooi 2011), of stiffness k_r = k_t R^2 (the tangential spring at
        the lever R = r_i r_j / (r_i + r_j)) and critically damped, like the tangential one; its
        moment `turn` is kept in the state and split anew into its parts across and along the
        current normal. Across the normal it yields at mu_r R F_n; about the normal at (2/3) mu
        mu_r R F_n, the Coulomb torque of a contact patch of radius mu_r R (the rolling couple's
        lever)."""
        m = self.model
        r = r_i * r_j / (r_i + r_j)
        k_r = k_t * r * r
        eta_r = 2.0 * ti.sqrt(k_r / ti.max(inv_inertia_sum, 1e-30))
        lever = m.rolling_friction[None] * r * push
        spin_rate = relative.dot(normal) * normal
        roll, roll_turn = self._yield(turn - turn.dot(normal) * normal, relative - spin_rate, k_r, eta_r,
                                      lever, span, dt)
        spin, spin_turn = self._yield(turn.dot(normal) * normal, spin_rate, k_r, eta_r,
                                      2.0 / 3.0 * m.friction[None] * lever, span, dt)
        new_turn = roll_turn + spin_turn
        energy = 0.5 * new_turn.norm_sqr() / k_r  # k_t > 0 wherever the contact acts
        return roll + spin, new_turn, energy

    @ti.func
    def _yield(self, moment, rate, k_r, eta_r, limit, span, dt):
        """One part of the rolling spring: its moment after the substep's rotation, damped, as
        the mean couple over the substep (x span, like the tangential force), capped at `limit`
        (the spring then carries it); (couple, new moment)."""
        moment -= k_r * rate * (span * dt)
        couple = (moment - eta_r * rate) * span
        size = couple.norm()
        if size > limit:
            couple *= limit / size
            moment = couple / ti.max(span, 1e-30)
        return couple, moment

    @ti.func
    def linear_normal(self, overlap, rate, r_i, r_j, m_eff, dt):
        """The linear law's (mean compressive force over the substep, N; the fraction of the
        substep in contact; tangential stiffness N/m and damping N s/m; stored energy J)."""
        m = self.model
        k = ti.min(contact_stiffness(m.youngs_modulus[None], effective_radius(r_i, r_j)),
                   m_eff * m.contact_omega_sqr[None])
        eta = 2.0 * self.damping_ratio(ti.sqrt(k / m_eff) * dt) * ti.sqrt(k * m_eff)
        # the overlap taken linear over the substep: the part of it with overlap > 0
        start, end = dt, dt
        if overlap > 0.0:
            start = 0.0
        elif rate > 0.0:
            start = ti.min(dt, -overlap / rate)
        if rate < 0.0 and overlap > 0.0:
            end = ti.min(dt, overlap / -rate)
        span = ti.max(end - start, 0.0)
        # its mean compressive force: the impulse of k delta(s) + eta delta' over it, / dt
        push = (k * (overlap * span + 0.5 * rate * (end * end - start * start)) + eta * rate * span) / dt
        push = ti.max(push, 0.0)  # contacts push, never pull: the damper's tail is cut off
        k_t = TANGENTIAL_STIFFNESS_RATIO * k
        eta_t = 2.0 * TANGENTIAL_DAMPING_RATIO * ti.sqrt(k_t * TANGENTIAL_STIFFNESS_RATIO * m_eff)
        return push, span / dt, k_t, eta_t, 0.5 * k * ti.max(overlap, 0.0) ** 2

    @ti.func
    def hertz_normal(self, overlap, rate, r_i, r_j, m_eff, rigid: ti.template()):
        """Hertz-Mindlin (no-slip) at the material's stiffness (Johnson, Contact Mechanics,
        1985, 4.2 and 7.2; the form of Di Renzo & Di Maio 2004): F_n = 4/3 E* sqrt(R* delta)
        delta, k_t = 8 G* sqrt(R* delta), both damped by 2 sqrt(5/6) beta sqrt(S m*) with S the
        normal (2 E* sqrt(R* delta)) or tangential stiffness (Tsuji, Tanaka & Ishida 1992), beta
        calibrated on the clamped law for the restitution (hertz_beta). E* = E / (1 - nu^2) against a rigid body, half that
        between two elements; G* likewise from G / (2 - nu). The same five figures as
        linear_normal; the force is the one at the substep's start."""
        m = self.model
        share = 1.0 if ti.static(rigid) else 0.5
        nu = ti.static(self.model.material.poisson_ratio)
        e_star = share * m.youngs_modulus[None] / (1.0 - nu * nu)
        g_star = share * m.youngs_modulus[None] / (2.0 * (1.0 + nu) * (2.0 - nu))
        r_star = r_i * r_j / (r_i + r_j)
        push, span, k_t, eta_t, stored = 0.0, 0.0, 0.0, 0.0, 0.0
        if overlap > 0.0:
            contact_radius = ti.sqrt(r_star * overlap)
            s_n, k_t = 2.0 * e_star * contact_radius, 8.0 * g_star * contact_radius
            damping = HERTZ_DAMPING * m.hertz_beta[None]
            push = ti.max(4.0 / 3.0 * e_star * contact_radius * overlap + damping * ti.sqrt(s_n * m_eff) * rate, 0.0)
            eta_t = damping * ti.sqrt(k_t * m_eff)
            span = 1.0
            stored = 8.0 / 15.0 * e_star * contact_radius * overlap * overlap
        return push, span, k_t, eta_t, stored

    @ti.func
    def ground(self, x, v, w, radius, inv_mass, inv_inertia, slip, turn, dt):
        """The same against the ground plane y = 0 (nothing when the scene has none)."""
        force, torque, energy, new_slip, new_turn = vec3(0.0), vec3(0.0), 0.0, vec3(0.0), vec3(0.0)
        if ti.static(self.model.solver.ground):
            overlap = radius - x[1]
            if may_touch(overlap, -v[1], dt):
                force, torque, energy, new_slip, new_turn = self.spheres(
                    ti.math.vec3(0.0, -1.0, 0.0), overlap, radius, GROUND_RADIUS, inv_mass, 0.0, inv_inertia,
                    0.0, v, ti.math.vec3(0.0), w, ti.math.vec3(0.0), slip, turn, dt, True)
        return force, torque, energy, new_slip, new_turn

