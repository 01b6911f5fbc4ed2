"""Stress tests: the stable time step against the solver's bound, violent inputs, a short soak.

The cases are bench/stress_cases.py's and bench/stress_dt.py's, at their small size: a
1.0 x 1.0 x 0.3 m box of the `wall` scene's material, spacing and anchoring (300 elements,
crushing on, no dust) instead of the 3,000-element scene, and fewer frames; `python main.py
bench stress` runs the full sizes. A violent input passes when it either runs with bounded
energy (never above 1 + ENERGY_MARGIN times its t = 0 value: input kinetic + initial elastic +
gravity potential) and finite state, or stops with a one-sentence ConfigError /
SimulationError.
"""
import dataclasses

import pytest

from bench import stress_cases as cases
from bench import stress_dt
from ti_sim.config import SolverConfig
from ti_sim.world import World


def small_box_world(step_bound="spectral", **material_changes):
    from scenes.wall import SCENE
    material = dataclasses.replace(SCENE.material, **cases.UNBREAKABLE, **material_changes)
    world = World(cases.box_packing(cases.STABLE_BOX, cases.STABLE_SPACING), material,
                  SolverConfig(gravity=(0.0, 0.0, 0.0), ground=False, step_bound=step_bound))
    return world


def describe(r):
    keys = ("outcome", "message", "max_energy_ratio", "energy_in", "frames_run", "state_finite",
            "bonds_broken", "grid_overflow")
    return ", ".join(f"{k}={r.get(k)!r}" for k in keys)


# ----------------------------------------------------------------------------- stable dt
@pytest.mark.parametrize("changes", [
    {},
    {"youngs_modulus": 5.0e8, "density": 200.0},     # stiffness / mass x100
    {"youngs_modulus": 5.0e6, "density": 20000.0},   # stiffness / mass x0.001
    {"bond_damping_ratio": 0.2},
    {"bond_damping_ratio": 1.0},
], ids=["wall material", "E x10 rho x0.1", "E x0.1 rho x10", "bond damping 0.2", "bond damping 1"])
def test_stable_dt_bound_is_safe_and_tight(cpu, changes):
    """Energy stays bounded at the solver's bound dt_limit (safe) and blows up 5% above it:
    the spectral bound is the bonded box's real limit, for several stiffness/mass ratios and
    bond damping (the box has no ground and no contacts, so the bond network is all there is)."""
    world = small_box_world(**changes)
    v0, w0 = cases.perturbation(world.n_elements)
    stable, ratio, done, _ = stress_dt.energy_trial(world, world.dt_limit, v0, w0)
    assert stable, (f"energy grew x{ratio:.3g} within {done} substeps at dt = dt_limit = "
                    f"{world.dt_limit:.3g} s: the solver's bound is not safe")
    stable, ratio, done, _ = stress_dt.energy_trial(world, 1.05 * world.dt_limit, v0, w0)
    assert not stable, (f"energy stayed within x{stress_dt.STABLE_GROWTH:g} for {done} substeps at "
                        f"1.05 x dt_limit: the bound is not the real limit")


def test_gershgorin_bound_is_safe_and_within_2x(cpu):
    """solver.step_bound = "gershgorin": safe at its bound, and unstable at twice it."""
    world = small_box_world(step_bound="gershgorin")
    v0, w0 = cases.perturbation(world.n_elements)
    assert stress_dt.energy_trial(world, world.dt_limit, v0, w0)[0], "the Gershgorin bound is not safe"
    assert not stress_dt.energy_trial(world, 2.0 * world.dt_limit, v0, w0)[0], "more than 2x cautious"


# ----------------------------------------------------------------------------- violent inputs
@pytest.mark.parametrize("factor", [10.0, 100.0], ids=["10x (80 m/s)", "100x (800 m/s)"])
def test_fast_impact_hits_with_bounded_energy(cpu, factor):
    r = cases.case_impact("small", factor)
    assert r["outcome"] == "bounded", describe(r)
    assert r["max_energy_ratio"] <= 1.0 + cases.ENERGY_MARGIN, describe(r)
    assert r["hit"] and not r["tunnelled_silently"], \
        (f"the {r['ball_speed_in']:.0f} m/s ball did not hit: {r['bonds_broken']} bonds broken, "
         f"{r['elements_moving']} elements moving, momentum lost {r['ball_momentum_lost']:.3f}")
    assert abs(r["mass_balance_error"]) < 1e-4, f"mass not conserved: {r['mass_balance_error']:.2e}"


def test_pile_dropped_from_height_keeps_energy_bounded(cpu):
    """Bounded means the run went to its end with the energy within the margin: a run that
    the guards stopped does not count."""
    r = cases.case_pile("small")
    assert r["state_finite"], describe(r)
    assert r["outcome"] == "bounded", describe(r)


def test_half_overlapping_elements_keep_energy_bounded(cpu):
    r = cases.case_overlap("small")
    assert r["elastic_in"] > 0.5 * r["energy_in"], "the start should be dominated by the overlap energy"
    assert r["outcome"] == "bounded", describe(r)


def test_projectile_inside_the_object_at_start(cpu):
    r = cases.case_inside("small")
    assert r["passes"], describe(r)
    if r["outcome"] == "stopped":
        assert r["names_index"], f"the error names no element: {r['message']!r}"
    else:
        assert r["state_finite"] and r["elastic_in"] > 0.0, describe(r)
        assert r["elements_moving"] > 0, "the ball inside pushed nothing out"


@pytest.mark.parametrize("name", ["open plane", "double-sided sheet", "flat box"])
def test_zero_thickness_mesh_through_the_cli_is_one_sentence(tmp_path, name):
    path = cases.zero_thickness_meshes(str(tmp_path))[name]
    returncode, lines, _ = cases.cli_zero_thickness(path, timeout=240)
    assert returncode == 2, f"exit status {returncode}, stderr: {lines}"
    assert not any("Traceback" in line for line in lines), "\n".join(lines)
    assert len(lines) == 1 and lines[0].startswith("error: ") and lines[0].endswith("."), lines
    assert path in lines[0], f"the sentence should name the file: {lines[0]!r}"


def test_zero_volume_mesh_given_to_build_packing_is_a_config_error():
    results = cases.case_zero_thickness_packing()
    for name, r in results.items():
        assert r["error"] is not None, f"{name}: build_packing accepted a zero-volume mesh"
        assert r["error"].count(". ") == 0 and r["error"].endswith("."), f"{name}: {r['error']!r}"


def test_debris_pool_overflow_goes_to_dust_and_conserves_mass(cpu):
    r = cases.case_debris_capacity("small", capacity=4)
    assert r["passes"], describe(r)
    assert r["elements_crushed"] > 0, "nothing crushed: the test needs crushing"
    assert r["debris_alive"] == 4 and r["debris_overflow"] > 0, \
        f"debris {r['debris_alive']} alive, {r['debris_overflow']} overflowed (pool of 4)"
    assert r["mass_dust"] > 0.0
    assert abs(r["mass_balance_error"]) < 1e-4, \
        (f"elements {r['mass_elements']:.4f} + debris {r['mass_debris']:.4f} + dust {r['mass_dust']:.4f} "
         f"kg vs {r['total_mass']:.4f} kg")


def test_cell_capacity_overflow_is_counted_not_silent(cpu):
    r = cases.case_grid_capacity("small", "cell_capacity", 2)
    assert r["grid_overflow"] > 0, "2 elements per grid bucket cannot hold this wall, yet no overflow was counted"
    assert r["passes"], describe(r)
    assert r["state_finite"]


def test_break_log_truncates_while_the_count_goes_on(cpu):
    r = cases.case_break_log("small", capacity=8)
    assert r["passes"], describe(r)
    assert r["log_count"] > 8 and r["log_entries"] == 8, f"{r['log_count']} breaks, {r['log_entries']} logged"
    assert r["log_truncated"], "a log holding 8 of its breaks does not say it was truncated"
    assert r["log_count"] == r["bonds_broken"], \
        f"break count {r['log_count']} vs bonds broken by mode {r['bonds_broken']}"
    assert r["log_modes_valid"]


def test_nan_in_one_element_is_caught_within_one_frame_and_named(cpu):
    r = cases.case_nan_injected("small", at_frame=2)
    assert r["outcome"] == "stopped" and r["error_type"] == "SimulationError", describe(r)
    assert r["detected_within_one_frame"], f"injected before frame 2, detected in frame {r['detected_at_frame']}"
    assert r["names_victim"], f"the message should name element {r['victim']}: {r['message']!r}"
    assert "non-finite" in r["message"] and r["message"].endswith(".")


def test_dt_above_the_stable_limit_does_not_diverge_silently(cpu):
    r = cases.case_dt_over_limit("small", 1.5, frames=4, breakable=False)
    assert r["passes"], describe(r)


# ----------------------------------------------------------------------------- soak
def test_short_soak_with_rethrows_and_resets(cpu):
    """300 frames (after a 100-frame warm-up) of the small wall at 20 substeps per frame, a ball
    every 25 frames, a reset every 100: no NaN, and resident memory does not grow."""
    r, samples = cases.soak(frames=300, size="small", substeps=20, throw_every=25, reset_every=100,
                            sample_every=25)
    assert r["error"] is None, r["error"]
    assert r["frames_done"] == 300 and r["state_finite"]
    assert r["throws"] == 12 and r["resets"] == 3
    assert r["max_bonds_broken"] > 0, "the balls broke nothing: the soak exercised no breaking"
    assert r["max_energy_over_budget"] <= 1.0 + cases.ENERGY_MARGIN, \
        (f"energy reached {r['max_energy_over_budget']:.3f} x the wall at rest plus the balls thrown since "
         "the last reset")
    assert r["rss_growth_mb"] < 4.0, \
        f"resident memory grew {r['rss_growth_mb']:.2f} MB over 300 frames: {samples['rss_mb']}"


@pytest.mark.parametrize("end", [0, 1], ids=["minimum", "maximum"])
def test_window_sliders_at_their_extremes_stay_stable(cpu, end):
    """Every slider of the window at one end of its range, through the API it drives, for 200
    frames on the small wall: the material rebuilt with E and the strength multiplier, the
    contacts set live, and a ball of the slider's speed, radius and density thrown at it
    (again every 50 frames). No divergence: the guards stay quiet and the state finite."""
    import dataclasses
    from app.window import LIVE_RANGES, REBUILD_RANGES
    from scenes import get_scene
    from ti_sim.config import Projectile
    from ti_sim.simulation import Simulation
    from ti_sim.world import World
    pick = {name: span[end] for name, span in {**LIVE_RANGES, **REBUILD_RANGES}.items()}
    scene = get_scene("wall")
    k, m = pick["strength"], scene.material
    material = dataclasses.replace(m, youngs_modulus=pick["youngs_modulus"],
                                   tensile_strain_limit=m.tensile_strain_limit * k,
                                   shear_strain_limit=m.shear_strain_limit * k,
                                   bending_angle_limit=m.bending_angle_limit * k,
                                   twist_angle_limit=m.twist_angle_limit * k)
    packing = cases.box_packing((1.0, 1.0, 0.3), scene.spacing)
    world = World(packing, material, scene.solver, kinematic=scene.anchored(packing.positions))
    world.set_parameters(restitution=pick["restitution"], friction=pick["friction"],
                         rolling_friction=pick["rolling_friction"])
    sim = Simulation(world, packing=packing)
    radius = pick["ball_radius"]
    ball = Projectile(position=(0.0, 0.5, -(0.15 + radius + 0.05)), velocity=(0.0, 0.0, pick["ball_speed"]),
                      radius=radius, density=pick["ball_density"])
    for frame in range(200):
        if frame % 50 == 0:
            world.throw(ball)
        sim.step_frame(1.0 / 30.0)  # raises SimulationError on a NaN or a grown energy
    assert cases.state_finite(world)
