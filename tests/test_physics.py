"""The EDEM solver against closed forms and invariants."""
import math

import numpy as np
import pytest

from ti_sim.config import ConfigError, MaterialConfig, SolverConfig
from ti_sim.world import World

from .bodies import lattice, spheres

UNBREAKABLE = dict(tensile_strain_limit=10.0, shear_strain_limit=10.0, bending_angle_limit=10.0,
                   twist_angle_limit=10.0)
FREE_SPACE = SolverConfig(gravity=(0.0, 0.0, 0.0), ground=False)


def run(world, steps, dt=None):
    dt = world.dt_max if dt is None else dt
    for _ in range(steps):
        world.substep(dt, world.time, 0.0)
        world.time += dt


def cube_cell(spacing):
    """(mass kg, moment of inertia kg m^2) of a lattice cell of the default material: the
    cube's mass on a sphere of its volume (bonds.element_mass_properties)."""
    mass = MaterialConfig().density * spacing ** 3
    return mass, 0.4 * mass * (np.cbrt(3.0 / (4.0 * np.pi)) * spacing) ** 2


def momenta(s, mass, inertia):
    """(linear, angular about the origin) momentum of the elements of read_state() `s`, for
    scalar or per-element masses and moments of inertia."""
    x, v, w = (s[k].astype(np.float64) for k in ("x", "v", "w"))
    mass, inertia = np.broadcast_to(mass, len(v))[:, None], np.broadcast_to(inertia, len(v))[:, None]
    return (mass * v).sum(0), (mass * np.cross(x, v)).sum(0) + (inertia * w).sum(0)


def test_bar_axial_wave_speed(arch):
    spacing, n = 0.05, 240
    material = MaterialConfig(bond_damping_ratio=0.0, **UNBREAKABLE)
    world = World(lattice((n, 1, 1), spacing), material, FREE_SPACE)
    k = material.youngs_modulus * spacing ** 2 / spacing
    m = material.density * spacing ** 3
    speed_closed_form = spacing * math.sqrt(k / m)  # sqrt(k_eff L / (m / L))
    x0 = 60 * spacing
    x = world.read_state()["x"][:, 0]
    width = 6 * spacing
    # a right-going pulse: velocity v and strain -v/c in step, so it does not split
    amplitude = 0.1  # m/s: displacements well above float32 resolution at x ~ 10 m
    v = np.zeros((n, 3), np.float32)
    v[:, 0] = amplitude * np.exp(-0.5 * ((x - x0) / width) ** 2)
    strain = -v[:, 0] / speed_closed_form
    displacement = np.cumsum(strain) * spacing
    displacement -= displacement[-1]
    pos = world.read_state()["x"]
    pos[:, 0] += displacement
    world.set_state(x=pos, v=v)

    def pulse_centre():
        vel = world.read_state()["v"][:, 0]
        weight = vel ** 2
        return float((x * weight).sum() / weight.sum())

    travel_time = 100 * spacing / speed_closed_form
    steps = int(travel_time / world.dt_max)
    c0, t0 = pulse_centre(), world.time
    run(world, steps)
    measured = (pulse_centre() - c0) / (world.time - t0)
    print(f"wave speed {measured:.2f} m/s, closed form {speed_closed_form:.2f} m/s")
    assert measured == pytest.approx(speed_closed_form, rel=0.05), \
        f"wave speed {measured:.2f} m/s vs sqrt(k L / m') = {speed_closed_form:.2f} m/s (5% allowed)"


def test_energy_drift_and_momentum_without_damping(arch):
    from bench import stress_dt
    world = stress_dt.undamped_lattice(FREE_SPACE)
    mass, inertia = cube_cell(stress_dt.ENERGY_LATTICE[1])
    p0, l0 = momenta(world.read_state(), mass, inertia)
    worst = stress_dt.energy_error(world, 10_000)
    p1, l1 = momenta(world.read_state(), mass, inertia)
    print(f"energy drift {worst:.4%} over 10,000 substeps; momentum {p0} -> {p1}")
    assert worst < 0.005, f"total energy drifted by {worst:.3%} over 10,000 substeps (0.5% allowed)"
    assert np.allclose(p1, p0, rtol=1e-4, atol=1e-7 * mass), f"linear momentum {p0} -> {p1}"
    assert np.allclose(l1, l0, rtol=1e-3, atol=1e-6 * mass), f"angular momentum {l0} -> {l1}"


def test_free_sphere_keeps_spin_and_analytic_orientation(arch):
    world = World(spheres([[0.0, 1.0, 0.0]], 0.1), MaterialConfig(), FREE_SPACE)
    omega = np.array([0.3, 2.0, -1.1])
    world.set_state(w=omega[None].astype(np.float32))
    dt = 1e-3
    run(world, 1500, dt)
    s = world.read_state()
    assert np.allclose(s["w"][0], omega, atol=1e-6), f"angular velocity changed: {s['w'][0]} vs {omega}"
    angle = np.linalg.norm(omega) * world.time
    axis = omega / np.linalg.norm(omega)
    expected = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
    q = s["q"][0] * np.sign(s["q"][0][0] * expected[0])
    assert np.allclose(q, expected, atol=2e-4), f"orientation {q} vs analytic {expected}"


def test_bonded_piece_in_free_flight_moves_as_the_rigid_body_solution(cpu):
    """A 3 x 3 x 3 piece of bonded cubes thrown spinning through free space, at the default
    step with the default shortcuts (sleeping on): a cube of cubes has an isotropic inertia
    tensor, so it turns at constant omega about its centre of mass, which moves at constant
    velocity (Euler's equations; Goldstein, Classical Mechanics, 5.5). Each element follows
    c + v t + R(omega t)(x0 - c) and turns as exp(omega t), over a second (1.7 rad spun), and
    the momenta are kept."""
    from scipy.spatial.transform import Rotation
    spacing = 0.05
    world = World(lattice((3, 3, 3), spacing, origin=(0.0, 1.0, 0.0)), MaterialConfig(), FREE_SPACE)
    x0 = world.read_state()["x"].astype(np.float64)
    centre = x0.mean(0)
    velocity, omega = np.array([1.0, 0.5, -0.3]), np.array([0.7, -0.4, 1.5])
    world.set_state(v=(velocity + np.cross(omega, x0 - centre)).astype(np.float32),
                    w=np.tile(omega, (len(x0), 1)).astype(np.float32))
    mass, inertia = cube_cell(spacing)
    p0, l0 = momenta(world.read_state(), mass, inertia)
    for _ in range(30):
        world.advance(1.0 / 30.0)
    s, t = world.read_state(), world.time
    turn = Rotation.from_rotvec(omega * t)
    expected = centre + velocity * t + turn.apply(x0 - centre)
    error = np.abs(s["x"] - expected).max()
    q_expected = np.roll(turn.as_quat(), 1)  # (w, x, y, z)
    q = s["q"] * np.sign(s["q"][:, :1] * q_expected[0])
    p1, l1 = momenta(s, mass, inertia)
    print(f"t = {t:.3f} s: largest position error {error:.2e} m, orientation {np.abs(q - q_expected).max():.2e}")
    assert world.stats().elements_asleep == 0, "a piece in flight fell asleep"
    assert error < 5e-5, f"elements {error * 1e3:.3f} mm from the rigid-body solution (0.05 mm allowed)"
    assert np.abs(q - q_expected).max() < 2e-4, "element orientations left exp(omega t)"
    assert np.allclose(p1, p0, rtol=1e-5), f"linear momentum {p0} -> {p1}"
    assert np.allclose(l1, l0, rtol=1e-4), f"angular momentum {l0} -> {l1}"


def test_bar_pulled_apart_breaks_at_stretch_limit(arch):
    spacing, n = 0.05, 12
    limit = 2e-3
    material = MaterialConfig(tensile_strain_limit=limit, shear_strain_limit=1.0, bending_angle_limit=1.0,
                              twist_angle_limit=1.0, bond_damping_ratio=0.5)
    kinematic = np.zeros(n, bool)
    kinematic[[0, -1]] = True
    world = World(lattice((n, 1, 1), spacing), material, FREE_SPACE, kinematic=kinematic)
    speed = 0.002
    v = np.zeros((n, 3), np.float32)
    v[0, 0], v[-1, 0] = -speed, speed
    world.set_state(v=v)
    length = (n - 1) * spacing
    while world.stats().bonds_intact == n - 1 and world.time < 1.0:
        run(world, 20)
    log = world.break_log()
    assert len(log["time"]) >= 1 and log["mode"][0] == "tension", f"no tension break: {log['mode'][:3]}"
    strain_at_break = 2 * speed * float(log["time"][0]) / length
    print(f"first break strain {strain_at_break:.6f}, limit {limit}")
    assert strain_at_break == pytest.approx(limit, rel=0.02), \
        f"first break at strain {strain_at_break:.5f}, limit {limit} (2% allowed)"


@pytest.mark.parametrize("mode, axis", [("bending", 2), ("twist", 0)])
def test_rotated_bond_breaks_in_its_mode(arch, mode, axis):
    spacing = 0.05
    limit = 0.02
    material = MaterialConfig(tensile_strain_limit=1.0, shear_strain_limit=1.0,
                              bending_angle_limit=limit, twist_angle_limit=1.5 * limit)
    world = World(lattice((2, 1, 1), spacing), material, FREE_SPACE, kinematic=[True, True])
    rate = 0.5
    w = np.zeros((2, 3), np.float32)
    w[0, axis], w[1, axis] = -rate, rate  # equal and opposite: a pure moment on the bond
    world.set_state(w=w)
    dt = 1e-4
    while world.stats().bonds_intact == 1 and world.time < 1.0:
        run(world, 5, dt)
    log = world.break_log()
    assert log["mode"] == [mode], f"expected one {mode} break, got {log['mode']}"
    expected = limit if mode == "bending" else 1.5 * limit
    angle_at_break = 2 * rate * float(log["time"][0])
    print(f"{mode} break at {angle_at_break:.5f} rad")
    assert angle_at_break == pytest.approx(expected, rel=0.02), \
        f"{mode} break at {angle_at_break:.4f} rad, limit {expected} rad"


def test_same_seed_runs_are_bit_identical(cpu):
    from ti_sim.config import Projectile
    results = []
    for _ in range(2):
        world = World(lattice((10, 8, 3), 0.05, origin=(0.0, 0.026, 0.0)), MaterialConfig(), SolverConfig())
        world.throw(Projectile(position=(0.2, 0.2, -0.5), velocity=(0.0, 0.0, 12.0), radius=0.06))
        for _ in range(6):
            world.advance(1 / 60)
        results.append(world.read_state())
    assert results[0]["bond_state"].any(), "the throw should break bonds for this test to mean much"
    for key in results[0]:
        assert np.array_equal(results[0][key], results[1][key]), f"{key} differs between identical runs"


def test_dt_above_stable_limit_is_refused(cpu):
    body = lattice((3, 1, 1), 0.05)
    with pytest.raises(ConfigError, match="above the stable limit"):
        World(body, MaterialConfig(), SolverConfig(dt=1.0))


def test_config_rejects_non_positive_parameters():
    with pytest.raises(ConfigError, match="youngs_modulus"):
        MaterialConfig(youngs_modulus=-1.0)
    with pytest.raises(ConfigError, match="restitution"):
        MaterialConfig(restitution=0.0)


def test_cantilever_tip_deflection_matches_euler_bernoulli(cpu):
    """Clamped irregular-packed beam under its own weight: deflection q x^2 (6L^2 - 4Lx + x^2)
    / (24 E I) with the calibration k_n = E A / L, k_s = k_n, k_b = E J / 2L, k_t = E J / L."""
    import trimesh
    from ti_sim.packing import pack_mesh
    length, height, spacing, clamp = 1.0, 0.1, 0.025, 0.1
    beam = trimesh.creation.box(extents=(length + clamp, height, height))
    beam.apply_translation(((length - clamp) / 2, 0.5, 0.0))
    packing = pack_mesh(beam, spacing, seed=3, with_pieces=False)
    clamped = packing.positions[:, 0] < 0.0
    g = 1.0
    material = MaterialConfig(bond_damping_ratio=0.0, **UNBREAKABLE)
    omega_1 = 3.516 * math.sqrt(material.youngs_modulus * height ** 2 / 12 / material.density) / length ** 2
    solver = SolverConfig(gravity=(0.0, -g, 0.0), ground=False, global_damping=2.0 * omega_1)
    world = World(packing, material, solver, kinematic=clamped)
    world.advance(0.6)  # ten time constants of the critically damped first mode
    x = world.read_state()["x"]
    tip = packing.positions[:, 0] > length - 1.5 * spacing
    x_tip = float(packing.positions[tip, 0].mean())
    measured = -float((x[tip, 1] - packing.positions[tip, 1]).mean())
    q = material.density * g * height * height
    inertia = height ** 4 / 12
    expected = q * x_tip ** 2 * (6 * length ** 2 - 4 * length * x_tip + x_tip ** 2) / (24 * material.youngs_modulus * inertia)
    print(f"tip deflection {measured * 1e3:.3f} mm, Euler-Bernoulli {expected * 1e3:.3f} mm")
    tip_speed = float(np.abs(world.read_state()["v"][tip, 1]).max())
    assert tip_speed / omega_1 < 0.01 * expected, f"beam not at rest: tip moves at {tip_speed:.2e} m/s"
    assert measured == pytest.approx(expected, rel=0.10), \
        f"tip deflection {measured * 1e3:.3f} mm vs Euler-Bernoulli {expected * 1e3:.3f} mm (10% allowed)"


def test_nan_guard_names_the_element_within_one_frame(arch):
    """A non-finite velocity in one element stops the next advance with a sentence naming that
    element, before the contacts can spread it; a finite state passes the check."""
    from ti_sim.config import SimulationError
    world = World(lattice((6, 3, 2), 0.1, origin=(0.0, 0.06, 0.0)), MaterialConfig(), SolverConfig())
    world.advance(1.0 / 30.0)  # finite: no error
    v = world.state.v.to_numpy()
    v[17] = (np.nan, 0.0, 0.0)
    world.set_state(v=v)
    with pytest.raises(SimulationError, match=r"element 17 \(rest position .*non-finite"):
        world.advance(1.0 / 30.0)
    v[17] = (0.0, 0.0, 0.0)
    v[4] = (0.0, np.inf, 0.0)
    world.reset()
    world.set_state(v=v)
    with pytest.raises(SimulationError, match=r"element 4 "):
        world.check_finite()


def test_block_at_rest_falls_asleep_and_a_ball_wakes_it(arch):
    """A bonded block resting on the ground sleeps after sleep_time and then does not move; a
    ball dropped on it wakes it and moves it. With sleeping off, nothing sleeps."""
    from ti_sim.config import Projectile
    body = lattice((6, 3, 2), 0.1, origin=(0.0, 0.05, 0.0))
    solver = SolverConfig()
    world = World(body, MaterialConfig(), solver)
    world.advance(0.5 * solver.sleep_time)
    assert world.stats().elements_asleep == 0, "asleep before sleep_time of calm"
    world.advance(solver.sleep_time + 0.1)
    assert world.stats().elements_asleep == world.n_elements
    x_asleep = world.read_state()["x"]
    world.advance(0.5)
    assert np.abs(world.read_state()["x"] - x_asleep).max() == 0.0, "a sleeper moved"
    world.throw(Projectile(position=(0.25, 0.6, 0.05), velocity=(0.0, -3.0, 0.0), radius=0.1))
    world.advance(0.1)
    s = world.stats()
    assert s.elements_asleep < world.n_elements // 2, f"{s.elements_asleep} still asleep after the hit"
    assert np.abs(world.read_state()["x"] - x_asleep).max() > 1e-5
    awake = World(body, MaterialConfig(), SolverConfig(sleep_speed=0.0))
    awake.advance(2.0 * solver.sleep_time)
    assert awake.stats().elements_asleep == 0



def test_sleeping_block_woken_by_a_ball_keeps_the_momentum(cpu):
    """Sleeping is a shortcut, so the switch must not make momentum: a bonded block at rest in
    free space falls asleep, then a ball hits it. The ball wakes it before they touch, and the
    momentum of ball and block after the hit is the ball's before it (no gravity, no ground:
    nothing else acts)."""
    from ti_sim.config import Projectile
    world = World(lattice((4, 4, 2), 0.1), MaterialConfig(), FREE_SPACE)
    world.advance(world.solver.sleep_time + 0.05)
    assert world.stats().elements_asleep == world.n_elements, "the block at rest should sleep"
    ball = Projectile(position=(0.15, 0.15, -0.3), velocity=(0.0, 0.0, 3.0), radius=0.1)
    world.throw(ball)
    mass = world.model.host["mass"].astype(np.float64)
    ball_mass = float(world.state.proj_mass.to_numpy()[0])

    def momentum():
        s = world.read_state()
        return momenta(s, mass, 0.0)[0] + ball_mass * s["proj_v"][0].astype(np.float64)

    before = momentum()
    world.advance(0.15)
    after = momentum()
    speeds = np.linalg.norm(world.read_state()["v"], axis=1)
    print(f"momentum {before} -> {after}; {world.stats().elements_asleep} asleep, fastest {speeds.max():.3f} m/s")
    assert world.stats().elements_asleep == 0 and speeds.max() > 0.1, "the ball did not wake and move the block"
    assert np.allclose(after, before, rtol=0.0, atol=1e-6 * np.linalg.norm(before)), \
        f"momentum {before} -> {after} across the wake"

def test_slowly_loaded_sleeper_wakes(cpu):
    """A sleeping bar whose end is then pulled slowly (below the sleep speed) wakes element by
    element through its changing bond forces and stretches along its whole length."""
    spacing, n = 0.05, 10
    kinematic = np.zeros(n, bool)
    kinematic[[0, -1]] = True
    world = World(lattice((n, 1, 1), spacing), MaterialConfig(), FREE_SPACE, kinematic=kinematic)
    world.advance(2.0 * world.solver.sleep_time)
    assert world.stats().elements_asleep == n - 2
    v = np.zeros((n, 3), np.float32)
    v[-1, 0] = 0.5 * world.solver.sleep_speed
    world.set_state(v=v)
    x0 = world.read_state()["x"][:, 0]
    world.advance(0.5)
    stretch = world.read_state()["x"][:, 0] - x0
    # quasi-static: displacement grows linearly along the bar towards the pulled end
    expected = stretch[-1] * np.arange(n) / (n - 1)
    assert np.abs(stretch[1:-1] - expected[1:-1]).max() < 0.1 * stretch[-1], stretch


@pytest.mark.parametrize("bound", ["spectral", "gershgorin"])
def test_live_contact_changes_recompute_the_stable_step(cpu, bound):
    """set_parameters(restitution=..., youngs_modulus=...) changes the contact terms of the
    step bound at once (bonds as built). Gershgorin's row sums are a closed form, so the
    substep is exactly theirs (and a world built with the new restitution has it); the spectral
    bound adds a stiffer or more damped ground by Weyl's inequality instead of solving again,
    so the substep is at most the exact limit for the new ground (it stays stable) and within
    10% of it. A fixed dt above the new bound is refused."""
    import dataclasses
    from ti_sim import bonds as bondlib
    from ti_sim import step_bound
    body = lattice((4, 2, 2), 0.05)
    material, solver = MaterialConfig(), SolverConfig(step_bound=bound)
    world = World(body, material, solver)
    before = world.dt_max
    mass, inertia = bondlib.element_mass_properties(body.volumes, material.density)
    consts = bondlib.bond_constants(body, material, mass, inertia)
    free = np.ones(len(mass), bool)
    for change in ({"restitution": 0.05}, {"youngs_modulus": 4.0 * material.youngs_modulus}):
        world.set_parameters(**change)  # more contact damping, stiffer contacts: a smaller step
        contacts = dataclasses.replace(material, **change)
        if bound == "gershgorin":
            omega, gamma = step_bound.gershgorin_limits(body, consts, mass, inertia, contacts)
            exact = float(step_bound.stable_step(omega, gamma))
            assert world.dt_max == pytest.approx(exact, rel=1e-12), (change, world.dt_max, exact)
            if "restitution" in change:  # a world built with this restitution has the same step
                assert world.dt_max == World(body, contacts, solver).dt_max
        else:
            k, c = step_bound.bond_network_matrices(body, consts, mass, inertia, free)
            ground = step_bound.ground_terms(body, mass, contacts, True)
            exact = min(step_bound.bond_network_step(k, c, *ground)[0],
                        step_bound.contact_row_step(body, mass, contacts, True)[0])
            assert 0.9 * exact < world.dt_max <= exact, (change, world.dt_max, exact)
        assert world.dt_max < before, (change, world.dt_max, before)
        world.set_parameters()
        assert world.dt_max == before, "back to the built contacts, back to the built step"
    fixed = World(body, material, SolverConfig(dt=0.99 * before, step_bound=bound))
    limit = fixed.dt_limit
    with pytest.raises(ConfigError, match="above the stable limit"):
        fixed.set_parameters(restitution=0.05)
    assert fixed.dt_max == 0.99 * before and fixed.dt_limit == limit, "a refused change changed the step"


def test_no_device_read_inside_the_substep_loop(cpu, monkeypatch):
    """advance() reads the device a fixed number of times per call (the NaN check, the guard's
    first budget), never per substep: while settling (damped, unbreakable) as in free flight.
    Counted on the host side of every field read."""
    import importlib
    field_module, matrix_module = importlib.import_module("taichi.lang.field"), importlib.import_module("taichi.lang.matrix")
    reads = {"n": 0}

    def counting(original):
        def read(*args, **kwargs):
            reads["n"] += 1
            return original(*args, **kwargs)
        return read

    for cls in (field_module.ScalarField, matrix_module.MatrixField):
        for name in ("__getitem__", "to_numpy"):
            monkeypatch.setattr(cls, name, counting(getattr(cls, name)))
    world = World(lattice((4, 2, 2), 0.05), MaterialConfig(), SolverConfig())
    counts = {}
    for mode in ("settling", "free"):
        if mode == "settling":
            world.model.relax(50.0)
        else:
            world.set_parameters()
        for substeps in (4, 64):
            world.reset()
            world.advance(1e-6)  # the energy budget, read once per reset
            reads["n"] = 0
            world.advance(substeps * world.dt_max)
            counts[(mode, substeps)] = reads["n"]
    for mode in ("settling", "free"):
        assert counts[(mode, 4)] == counts[(mode, 64)], f"device reads grow with the substeps: {counts}"
