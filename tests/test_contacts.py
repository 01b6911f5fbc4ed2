"""The contact law at the step the solver runs (world.dt_max), against closed forms.

Normal restitution: an isolated pair with a linear spring-dashpot rebounds at e times its
approach speed, whatever the phase at which the contact begins. Oblique impact of a solid
sphere on a rigid plane with Coulomb friction (rigid-body solution, e.g. Brach, Mechanical
Impact Dynamics, 1991, ch. 4; Wu, Thornton & Li, Powder Technology 2009): with
tan(theta) >= 3.5 mu (1 + e) the contact slides throughout, v_t'/v_t = 1 - mu (1 + e) /
tan(theta) and omega R = 2.5 mu (1 + e) v_n; below it the contact point stops slipping and
v_t' = 5/7 v_t (a compliant contact's slip rebounds a little: see the rolling-branch test). Chung & Ooi (Granular Matter 13:643, 2011), Test 4 (alumina, e = 0.98, mu =
0.092): v_t'/v_t rises from about 0.6 at small angles to 1 at grazing incidence, and the
spin peaks at the transition. Rolling resistance (the elastic-plastic spring of type C, Ai,
Chen, Rotter & Ooi, Powder Technology 206:269, 2011): a ball rolling on level ground slows at mu_r g / (1 + I / (m r^2));
spinning about the vertical, at (2/3) mu mu_r r m g / I (Coulomb friction over a patch of radius
mu_r r); it rests on slopes up to tan(theta) = mu_r, Ai et al.'s definition of mu_r.
"""
import math

import numpy as np
import pytest

from bench.accuracy_cases import BOUNCE_RADIUS, bounce, bounce_world
from ti_sim.config import MaterialConfig, Projectile, SolverConfig
from ti_sim.world import World

from .bodies import spheres

RADIUS = BOUNCE_RADIUS
RADIUS_HERTZ = 0.01
NO_GRAVITY = SolverConfig(gravity=(0.0, 0.0, 0.0))
FREE_SPACE = SolverConfig(gravity=(0.0, 0.0, 0.0), ground=False)
RESTITUTIONS = (0.1, 0.2, 0.4, 0.6, 0.8, 1.0)
GAPS = (0.0003, 0.0011, 0.0019)
"""Starting gaps, m: the contact begins at a different fraction of a substep for each (the
same as bench accuracy's CONTACT_PHASES)."""


def rebounds(world, start, restitutions=RESTITUTIONS):
    """{e: [rebound / approach for each gap]} with `start(gap)` setting up one run."""
    out = {}
    for e in restitutions:
        world.set_parameters(restitution=e, friction=0.0)
        out[e] = []
        for gap in GAPS:
            world.reset()
            out[e].append(start(world, gap))
    return out


def assert_restitution(measured, tolerance):
    worst = max(abs(r / e - 1.0) for e, runs in measured.items() for r in runs)
    print({e: [round(r, 4) for r in runs] for e, runs in measured.items()})
    assert worst <= tolerance, f"restitution off by up to {100 * worst:.2f}% (allowed {100 * tolerance:g}%)"


def test_sphere_on_ground_rebounds_at_e_at_the_default_step(arch):
    world = bounce_world("sphere-ground")
    assert_restitution(rebounds(world, bounce), 0.03)  # at the solver's own step


def test_two_spheres_rebound_at_e_at_the_default_step(cpu):
    world = bounce_world("sphere-sphere")
    assert_restitution(rebounds(world, bounce), 0.03)


def test_projectile_rebounds_from_an_element_at_e_at_the_default_step(cpu):
    world = World(spheres([[0.0, 0.0, 0.0]], RADIUS), MaterialConfig(), FREE_SPACE)
    ball_radius, speed = 0.04, 3.0

    def start(w, gap):
        w.throw(Projectile(position=(RADIUS + ball_radius + gap, 0.0, 0.0), velocity=(-speed, 0.0, 0.0),
                           radius=ball_radius, density=2000.0))
        w.advance(0.05)
        st = w.read_state()
        return float(st["proj_v"][0, 0] - st["v"][0, 0]) / speed
    assert_restitution(rebounds(world, start), 0.03)


def test_restitution_at_an_eighth_of_the_step(cpu):
    """The small-step limit: the same law, resolved finer."""
    world = bounce_world("sphere-sphere")
    measured = rebounds(world, lambda w, gap: bounce(w, gap, 0.02, w.dt_max / 8.0), (0.3, 0.9))
    assert_restitution(measured, 0.01)


def oblique(world, degrees, speed=1.0):
    """(v_t'/v_t, omega R / v_n, v_n'/v_n) of a non-spinning sphere hitting the ground at
    `degrees` from the normal."""
    theta = math.radians(degrees)
    v_t, v_n = speed * math.sin(theta), speed * math.cos(theta)
    world.reset()
    world.set_state(x=np.array([[0.0, RADIUS + 5e-4, 0.0]], np.float32),
                    v=np.array([[v_t, -v_n, 0.0]], np.float32))
    world.advance(0.05)
    st = world.read_state()
    return float(st["v"][0, 0]) / v_t, -float(st["w"][0, 2]) * RADIUS / v_n, float(st["v"][0, 1]) / v_n


@pytest.mark.parametrize("friction, restitution", [(0.5, 0.5), (0.092, 0.98), (0.3, 0.3)])
def test_oblique_impact_slides_as_the_rigid_body_solution(cpu, friction, restitution):
    world = World(spheres([[0.0, 0.3, 0.0]], RADIUS), MaterialConfig(friction=friction, restitution=restitution),
                  NO_GRAVITY)
    # well past the onset: near it the tangential spring's compliance still shows (Maw, Barber
    # & Fawcett, Wear 38:101, 1976)
    clear = math.degrees(math.atan(1.4 * 3.5 * friction * (1.0 + restitution)))
    for degrees in np.linspace(clear, 85.0, 4):
        ratio, spin, normal = oblique(world, degrees)
        rigid = 1.0 - friction * (1.0 + restitution) / math.tan(math.radians(degrees))
        rigid_spin = 2.5 * friction * (1.0 + restitution)
        print(f"{degrees:.1f} deg: v_t'/v_t {ratio:.4f} (rigid {rigid:.4f}), omega R / v_n {spin:.4f} "
              f"(rigid {rigid_spin:.4f}), v_n'/v_n {normal:.4f}")
        assert ratio == pytest.approx(rigid, rel=0.02)
        assert spin == pytest.approx(rigid_spin, rel=0.02)
        assert normal == pytest.approx(restitution, rel=0.03)


def test_rolling_resistance_slows_rolling_and_spin_at_the_closed_form_rates_and_stops_them(cpu):
    """A ball rolling without slip on level ground under the couple mu_r R F_n (R = r against the
    ground, F_n = m g): m a = F_t and I alpha = -(F_t + mu_r m g) r give a = -mu_r g / (1 + I /
    (m r^2)), 5/7 mu_r g for a solid sphere, until it stops at v0 / |a|; then it stays put (the
    couple never turns the roll back). A ball spinning in place about the vertical slows at
    (2/3) mu mu_r r m g / I. At mu_r = 0 both go on at their start. At the default step."""
    v0, mu_r, mu = 0.5, 0.1, 0.5
    world = World(spheres([[0.0, RADIUS, 0.0]], RADIUS),
                  MaterialConfig(friction=mu, restitution=0.5, rolling_friction=mu_r), SolverConfig())
    mass, inertia = world.model.host["mass"][0], world.model.host["inertia"][0]
    rate = mu_r * 9.81 / (1.0 + inertia / (mass * RADIUS ** 2))
    spin_rate = 2.0 / 3.0 * mu * mu_r * RADIUS * mass * 9.81 / inertia  # rad/s^2

    def run(seconds, v, w):
        world.reset()
        world.set_state(v=np.array([v], np.float32), w=np.array([w], np.float32))
        world.advance(seconds)
        st = world.read_state()
        return st["v"][0], st["w"][0]

    def roll(seconds):
        v, w = run(seconds, [v0, 0.0, 0.0], [0.0, 0.0, -v0 / RADIUS])
        return float(v[0]), float(-w[2] * RADIUS)

    t = 0.4
    v, spin = roll(t)
    print(f"after {t} s: v {v:.4f} m/s, omega r {spin:.4f} (closed form {v0 - rate * t:.4f}); stops at {v0 / rate:.3f} s")
    assert v == pytest.approx(v0 - rate * t, rel=0.02)
    assert spin == pytest.approx(v, rel=0.02), "the ball should roll, not slide"
    for seconds in (1.3 * v0 / rate, 2.0 * v0 / rate):
        v, spin = roll(seconds)
        assert abs(v) < 1e-3 and abs(spin) < 1e-3, f"still moving after {seconds:.2f} s: v {v}, omega r {spin}"
    w0 = v0 / RADIUS
    _, w = run(t, [0.0, 0.0, 0.0], [0.0, w0, 0.0])
    print(f"spin after {t} s: {w[1]:.3f} rad/s (closed form {w0 - spin_rate * t:.3f}); stops at {w0 / spin_rate:.3f} s")
    assert float(w[1]) == pytest.approx(w0 - spin_rate * t, rel=0.02)
    _, w = run(1.3 * w0 / spin_rate, [0.0, 0.0, 0.0], [0.0, w0, 0.0])
    assert np.abs(w).max() * RADIUS < 1e-3, f"still spinning: {w} rad/s"
    world.set_parameters(rolling_friction=0.0)
    v, spin = roll(t)
    assert v == pytest.approx(v0, rel=0.005) and spin == pytest.approx(v0, rel=0.005), (v, spin)
    _, w = run(t, [0.0, 0.0, 0.0], [0.0, w0, 0.0])
    assert float(w[1]) == pytest.approx(w0, rel=0.005)


def test_rolling_resistance_holds_a_ball_on_slopes_below_atan_mu_r_and_no_steeper(cpu):
    """Ai et al.'s definition of mu_r: the steepest slope a ball rests on has tan(theta) = mu_r.
    Below it the spring holds the ball (and its moment is state: a snapshot restored there goes
    on bit for bit); above it the ball rolls down at g (sin theta - mu_r cos theta) / (1 + I /
    (m r^2)) (m a = m g sin theta - F_t, I a / r = F_t r - mu_r r m g cos theta). The slope is
    the ground under tilted gravity; at the default step."""
    mu_r, g = 0.1, 9.81

    def ball_on(theta):
        # awake throughout: a sleeper's contacts are not evaluated, so nothing would test the spring
        solver = SolverConfig(gravity=(g * math.sin(theta), -g * math.cos(theta), 0.0), sleep_speed=0.0)
        return World(spheres([[0.0, RADIUS, 0.0]], RADIUS),
                     MaterialConfig(friction=0.5, restitution=0.5, rolling_friction=mu_r), solver)

    world = ball_on(math.atan(0.5 * mu_r))
    world.advance(0.3)
    snapshot = world.snapshot()
    world.advance(0.2)
    held = world.read_state()
    assert np.abs(held["v"][0]).max() < 1e-3, f"a ball on a slope of tan 0.05 should rest: v {held['v'][0]}"
    world.restore(snapshot)
    world.advance(0.2)
    again = world.read_state()
    assert all(np.array_equal(held[k], again[k]) for k in ("x", "v", "q", "w")), "the restored ball went on differently"

    theta = math.atan(2.0 * mu_r)
    world = ball_on(theta)
    mass, inertia = world.model.host["mass"][0], world.model.host["inertia"][0]
    rate = g * (math.sin(theta) - mu_r * math.cos(theta)) / (1.0 + inertia / (mass * RADIUS ** 2))
    world.advance(0.4)
    v = float(world.read_state()["v"][0, 0])
    print(f"slope tan {2 * mu_r}: v {v:.4f} m/s after 0.4 s (closed form {rate * 0.4:.4f})")
    assert v == pytest.approx(rate * 0.4, rel=0.02)


def test_oblique_impact_sticks_below_the_onset_and_follows_chung_ooi(cpu):
    """Rolling branch at e = 0.5, mu = 0.5, small angles: the contact sticks throughout, and its
    slip, a critically damped oscillator of the normal period (k_t = 2/7 k_n on the tangential
    mass 2/7 m), ends reversed by (1 - w T) e^(-w T) with w T = pi / sqrt(1 - zeta^2) the
    contact's duration: v_t'/v_t = 1 - 2/7 (1 - (1 - w T) e^(-w T)) = 0.689, 3.6% under the
    rigid body's 5/7, which has no compliance. Then the Chung & Ooi Test 4 trend at e = 0.98."""
    world = World(spheres([[0.0, 0.3, 0.0]], RADIUS), MaterialConfig(friction=0.5, restitution=0.5), NO_GRAVITY)
    zeta = -math.log(0.5) / math.sqrt(math.pi ** 2 + math.log(0.5) ** 2)
    duration = math.pi / math.sqrt(1.0 - zeta ** 2)
    compliant = 1.0 - 2.0 / 7.0 * (1.0 - (1.0 - duration) * math.exp(-duration))
    for degrees in (3.0, 8.0):
        ratio, _, _ = oblique(world, degrees)
        print(f"mu 0.5, e 0.5, {degrees} deg: v_t'/v_t {ratio:.4f} (compliant {compliant:.4f}, rigid {5 / 7:.4f})")
        assert ratio == pytest.approx(compliant, rel=0.01)
    world.set_parameters(friction=0.092, restitution=0.98)
    angles = (5.0, 15.0, 25.0, 35.0, 45.0, 60.0, 75.0, 85.0)
    runs = [oblique(world, a) for a in angles]
    ratios = [r[0] for r in runs]
    spins = [r[1] * math.cos(math.radians(a)) for r, a in zip(runs, angles)]  # omega R / |v|
    print("C&O Test 4:", [f"{a:g}: {r:.3f} / {s:.3f}" for a, r, s in zip(angles, ratios, spins)])
    assert all(b >= a - 0.01 for a, b in zip(ratios, ratios[1:])), "v_t'/v_t must rise with the angle"
    assert 0.55 <= ratios[0] <= 5.0 / 7.0 + 0.01 and ratios[-1] >= 0.97
    onset = math.degrees(math.atan(3.5 * 0.092 * 1.98))
    peak = angles[int(np.argmax(spins))]
    assert abs(peak - onset) <= 12.0, f"spin peaks at {peak} deg, the transition is at {onset:.0f} deg"


def hertz_impact(world):
    """Step one substep at a time through an elastic impact: (peak force N, largest overlap m,
    duration s, substep s) of element 0 against element 1, or the ground when it is alone."""
    dt = world.dt_max
    st = world.read_state()
    mass = float(world.model.mass.to_numpy()[0])
    peak_force, peak_overlap, steps = 0.0, 0.0, 0
    for _ in range(200000):
        v_before = st["v"][0].copy()
        world.substep(dt, world.time, 0.0)
        world.time += dt
        st = world.read_state()
        if len(st["x"]) > 1:
            overlap = 2 * RADIUS_HERTZ - float(np.linalg.norm(st["x"][1] - st["x"][0]))
        else:
            overlap = RADIUS_HERTZ - float(st["x"][0, 1])
        force = mass * float(np.linalg.norm(st["v"][0] - v_before)) / dt
        if overlap > 0.0:
            steps += 1
            peak_force, peak_overlap = max(peak_force, force), max(peak_overlap, overlap)
        elif steps:
            return peak_force, peak_overlap, steps * dt, dt
    raise AssertionError("the contact did not end")



@pytest.mark.parametrize("case", ["sphere-plane", "sphere-sphere"])
def test_hertz_impact_matches_the_closed_form(cpu, case):
    """Chung & Ooi's Tests 1-2 (elastic normal impact of a sphere on a rigid plane and of two
    identical spheres) against Hertz (Johnson, Contact Mechanics, 11.1): delta_max = (15 m* v^2
    / (16 E* sqrt(R*)))^(2/5), F_max = 4/3 E* sqrt(R*) delta_max^(3/2), t_c = 2.943 delta_max /
    v, for v the approach speed. Glass-like spheres (E = 4.8e10 Pa, nu = 0.2, 2800 kg/m^3, R =
    1 cm) at 1 m/s, at the solver's own step; within 5%."""
    material = MaterialConfig(density=2800.0, youngs_modulus=4.8e10, restitution=1.0, friction=0.0,
                              contact_law="hertz", poisson_ratio=0.2)
    r, nu, e_mod = RADIUS_HERTZ, 0.2, 4.8e10
    mass = 2800.0 * 4.0 / 3.0 * math.pi * r ** 3
    if case == "sphere-plane":
        world = World(spheres([[0.0, 0.3, 0.0]], r), material, NO_GRAVITY)
        world.set_state(x=np.array([[0.0, r, 0.0]], np.float32), v=np.array([[0.0, -1.0, 0.0]], np.float32))
        e_star, r_star, m_star, approach = e_mod / (1 - nu * nu), r, mass, 1.0
    else:
        world = World(spheres([[0.0, 0.0, 0.0], [0.1, 0.0, 0.0]], r), material, FREE_SPACE)
        world.set_state(x=np.array([[0.0, 0.0, 0.0], [2 * r, 0.0, 0.0]], np.float32),
                        v=np.array([[0.5, 0.0, 0.0], [-0.5, 0.0, 0.0]], np.float32))
        e_star, r_star, m_star, approach = e_mod / (2 * (1 - nu * nu)), r / 2, mass / 2, 1.0
    delta = (15 * m_star * approach ** 2 / (16 * e_star * math.sqrt(r_star))) ** 0.4
    force = 4.0 / 3.0 * e_star * math.sqrt(r_star) * delta ** 1.5
    duration = 2.943 * delta / approach
    f, d, t, dt = hertz_impact(world)
    print(f"{case}: F {f:.4g} N (Hertz {force:.4g}), delta {d:.4g} m ({delta:.4g}), t_c {t:.4g} s "
          f"({duration:.4g}), {duration / dt:.0f} substeps")
    assert f == pytest.approx(force, rel=0.05)
    assert d == pytest.approx(delta, rel=0.05)
    assert t == pytest.approx(duration, rel=0.05)


def test_verlet_lists_hold_every_pair_that_may_touch_within_the_substep(cpu):
    """The neighbour lists are a superset of the contacts: in a gas of 300 loose spheres at
    random speeds of about 5 m/s (volume fraction 0.16, no gravity, no ground), after every
    substep unless the next one rebuilds them, every pair that overlaps or closes on the other
    within one substep (contacts.may_touch: overlap + closing speed x dt > 0) is in both
    spheres' lists. A pair missing would start its contact late, or one-sided. (The rebuild
    rule, every element within skin / 2 of where the lists were built, makes this exact for
    overlapping pairs; a pair only closing could be missed if both had come almost skin / 2
    toward each other, which the drift test could prevent at the price of more rebuilds.)"""
    from ti_sim.packing import loose_spheres
    rng = np.random.default_rng(7)
    radius, n = 0.05, 300
    centres = np.stack(np.meshgrid(*[np.arange(7)] * 3, indexing="ij"), -1).reshape(-1, 3)[:n]
    x0 = (0.14 * centres + rng.uniform(-0.02, 0.02, (n, 3))).astype(np.float32)
    world = World(loose_spheres(x0, radius), MaterialConfig(restitution=0.9, friction=0.3), FREE_SPACE)
    world.set_state(x=x0, v=rng.normal(0.0, 3.0, (n, 3)).astype(np.float32))
    grid, dt = world.grid, world.dt_max
    checked = rebuilt = touching = 0
    for _ in range(300):
        world.advance(dt)
        if grid.drift_exceeded[None]:
            rebuilt += 1
            continue
        s = world.read_state()
        x, v = s["x"].astype(np.float64), s["v"].astype(np.float64)
        delta = x[None, :, :] - x[:, None, :]
        dist = np.linalg.norm(delta, axis=2)
        np.fill_diagonal(dist, np.inf)
        closing = np.einsum("ijk,ijk->ij", v[:, None, :] - v[None, :, :], delta) / dist
        may_touch = 2.0 * radius - dist + np.maximum(closing, 0.0) * dt > 0.0
        count, lists = grid.neighbor_count.to_numpy(), grid.neighbors.to_numpy()
        listed = np.zeros_like(may_touch)
        for i in range(n):
            listed[i, lists[i, :count[i]]] = True
        missing = np.argwhere(may_touch & ~listed)
        assert len(missing) == 0, (f"{len(missing)} pairs that may touch are not listed, e.g. "
                                   f"{missing[0].tolist()} at t = {world.time:.5f} s")
        checked += 1
        touching += int(may_touch.sum()) // 2
    assert checked > 100 and rebuilt > 10 and touching > 100, (checked, rebuilt, touching)
