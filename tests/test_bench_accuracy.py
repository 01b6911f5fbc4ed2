"""The measures and knobs of `bench accuracy` on small bodies (the suite itself runs the wall)."""
import numpy as np
import pytest

from bench import accuracy_cases as cases
from ti_sim import bonds as bondlib
from ti_sim.config import MaterialConfig, Projectile, SolverConfig
from ti_sim.simulation import Simulation
from ti_sim.world import World

from .bodies import lattice

UNBREAKABLE = dict(tensile_strain_limit=10.0, shear_strain_limit=10.0, bending_angle_limit=10.0,
                   twist_angle_limit=10.0)


def cantilever(shape=(6, 2, 2), spacing=0.1):
    """A lattice bar anchored at its x = 0 face, above the ground, unstressed under gravity."""
    body = lattice(shape, spacing, origin=(0.0, 1.0, 0.0))
    anchored = body.positions[:, 0] < 0.5 * spacing
    return body, World(body, MaterialConfig(**UNBREAKABLE), SolverConfig(), kinematic=anchored)


def test_measures_on_known_cases():
    rng = np.random.default_rng(0)
    x = rng.standard_normal((50, 3))
    assert cases.position_rms(x, x) == 0.0
    assert cases.position_rms(x + [3e-3, 4e-3, 0.0], x) == pytest.approx(5e-3, rel=1e-9)
    assert cases.curve_distance([1, 2, 3], [1, 2, 3]) == 0.0
    assert cases.curve_distance([2, 2, 4], [1, 2, 3]) == pytest.approx(2.0 / 6.0)
    assert cases.relative_error(1.1, 1.0) == pytest.approx(0.1)
    # fragments: a chain 0-1-2-3 with its middle bond broken and element 3 crushed: live
    # elements 0 and 1 lie in a fragment of 2, element 2 is alone
    sizes = cases.fragment_sizes(np.array([[0, 1], [1, 2], [2, 3]]), [True, False, True],
                                 [True, True, True, False])
    assert sorted(sizes) == [1, 2, 2], f"element-weighted sizes {sizes}"
    # the size distance barely moves when the big fragment loses a few elements, and is
    # the log10 gap when everything shatters
    whole = np.full(2000, 2000)
    chipped = np.concatenate([np.full(1990, 1990), np.ones(10)])
    assert cases.size_distance(whole, whole) == 0.0
    assert cases.size_distance(chipped, whole) < 0.02
    assert cases.size_distance(np.ones(2000), whole) == pytest.approx(np.log10(2000.0))


def blob(resolution, centre=(0.0, 1.5, 0.0), lower=(-2.0, 0.0, -2.0), size=4.0):
    h = size / resolution
    axes = [lower[a] + (np.arange(resolution) + 0.5) * h for a in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    r2 = (X - centre[0]) ** 2 + (Y - centre[1]) ** 2 + (Z - centre[2]) ** 2
    return np.exp(-r2 / (2 * 0.4 ** 2)), lower, h


def test_dust_measures_conserve_mass_and_converge():
    fine, lo, h_fine = blob(48)
    coarse, _, h_coarse = blob(24)
    blocks = cases.block_mass(coarse, lo, h_coarse, lo, 4.0 / 16, (16, 16, 16))  # cells split
    assert blocks.sum() == pytest.approx(coarse.sum() * h_coarse ** 3, rel=1e-12)
    assert cases.mass_l1(fine, lo, h_fine, fine, lo, h_fine, 0.25) == 0.0
    assert cases.density_l1(fine, lo, h_fine, fine, lo, h_fine) < 1e-12  # resampling round-off
    errors = [cases.mass_l1(*blob(n), fine, lo, h_fine, 0.25) for n in (12, 24)]
    # cells of 1/3 m and 1/6 m against 1/12 m, compared on 1/4 m blocks: a blurred but
    # mass-true picture that sharpens with resolution
    assert errors[1] < 0.5 * errors[0] < 0.1, f"mass L1 of a sampled blob at 12, 24 cells: {errors}"
    moved, _, _ = blob(48, centre=(0.5, 1.5, 0.0))
    assert cases.mass_l1(moved, lo, h_fine, fine, lo, h_fine, 0.25) > 5 * errors[1]  # 0.5 m off
    dens = [cases.density_l1(*blob(n), fine, lo, h_fine) for n in (12, 24)]
    assert dens[1] < dens[0], f"density L1 at 12, 24 cells: {dens}"


def test_elastic_error_is_zero_for_a_rerun_and_falls_with_dt(cpu):
    _, world = cantilever()
    sim = Simulation(world)
    frame = 0.01
    base = world.dt_max

    def run(dt):
        return cases.run_frames(sim, 2, positions=True, frame_dt=frame, dt_max=dt)

    reference = run(base / 16)
    first = run(base)
    assert cases.elastic_errors(run(base), first, 0.1)["position_rms_m"] == 0.0, \
        "a rerun on the CPU must repeat bit for bit"
    errors = [cases.elastic_errors(run(base * f), reference, 0.1)["position_rms_m"] for f in (0.5, 0.25)]
    errors.insert(0, cases.elastic_errors(first, reference, 0.1)["position_rms_m"])
    motion = cases.position_rms(reference["positions"][-1], reference["start"])
    print(f"errors {errors} m, motion {motion:.3g} m")
    assert errors[0] > errors[1] > errors[2] > 0.0, f"errors at dt x 1, 1/2, 1/4: {errors}"
    # first order: (1 - 1/16) / (1/4 - 1/16) = 5 from dt to dt/4
    assert errors[0] / errors[2] > 3.0, f"errors at dt x 1, 1/2, 1/4: {errors}"
    assert errors[0] < 0.05 * motion, "the sag is resolved at the default dt"


def test_knobs_match_a_rebuilt_world_and_restore(cpu):
    body, world = cantilever()
    material, scale = world.material, 0.25
    saved = {name: getattr(world.model, name).to_numpy() for name in ("stiffness", "damping", "limit")}
    dt_max, e = world.dt_max, float(world.model.youngs_modulus[None])
    mass, inertia = bondlib.element_mass_properties(body.volumes, material.density)
    soft = MaterialConfig(**{**UNBREAKABLE, "youngs_modulus": material.youngs_modulus * scale})
    consts = bondlib.bond_constants(body, soft, mass, inertia)
    rebuilt = World(body, soft, world.solver, kinematic=world.model.host["kinematic"].astype(bool))
    with cases.stiffness_scaled(world, scale):
        np.testing.assert_allclose(world.model.stiffness.to_numpy(), consts["stiffness"], rtol=1e-6)
        np.testing.assert_allclose(world.model.damping.to_numpy(), consts["damping"], rtol=1e-6)
        assert world.dt_max == rebuilt.dt_max > dt_max, (world.dt_max, rebuilt.dt_max, dt_max)
        assert float(world.model.youngs_modulus[None]) == pytest.approx(soft.youngs_modulus, rel=1e-6)
    with cases.unbreakable(world):
        assert np.all(world.model.limit.to_numpy() >= 1e5 * saved["limit"])
    sleep = world.model.parameters.values["sleep_speed"]
    with cases.sleep_speed(world, 0.0):   # the reference's: nothing falls asleep
        assert float(world.model.sleep_speed[None]) == 0.0
    assert float(world.model.sleep_speed[None]) == pytest.approx(sleep, rel=1e-6) and sleep > 0.0
    for name, value in saved.items():
        assert np.array_equal(getattr(world.model, name).to_numpy(), value), f"{name} not restored"
    assert world.dt_max == dt_max and float(world.model.youngs_modulus[None]) == e and world.material is material
    # a ball thrown at the bar's end face along x, under gravity, placed 5 mm before contact
    ball = Projectile(position=(-1.0, 1.05, 0.05), velocity=(4.0, 0.5, 0.0), radius=0.1)
    placed = cases.ball_at_contact(world, ball, gap=0.005)
    x = world.read_state()["x"]
    clearance = (np.linalg.norm(x - placed.position, axis=1) - body.radii).min() - ball.radius
    assert clearance == pytest.approx(0.005, abs=1e-6)
    t = (placed.position[0] + 1.0) / 4.0  # time of flight
    assert placed.velocity[1] == pytest.approx(0.5 - 9.81 * t, rel=1e-6)
