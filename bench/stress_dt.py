"""The stable time step of `bench stress`, measured against the solver's bound
(World.dt_limit): geometric bisection of the largest dt at which a body's energy stays
bounded, for the bonded box (`measure_stable_dt`) and for contact-only spheres
(`measure_contact_dt`); tests/test_stress.py runs `energy_trial` at the bound and at twice it.
"""
import dataclasses
import math
import time

import numpy as np
import taichi as ti

from bench.stress_cases import (ENERGY_MARGIN, STABLE_BOX, STABLE_SPACING, UNBREAKABLE, box_packing,
                                mechanical_energy, perturbation, pile_positions)
from scenes.wall import SCENE
from ti_sim.config import MaterialConfig, SolverConfig
from ti_sim.packing import lattice, loose_spheres
from ti_sim.world import World

STABLE_GROWTH = 2.0        # a trial is stable when E(t) <= this x E(0) throughout
TRIAL_SUBSTEPS = 2000
CHECK_EVERY = 250
BISECT_RANGE = (1.0 / 16.0, 4.0)   # x dt_limit
BISECT_ITERATIONS = 12             # geometric: the bracket ends up 0.1 % wide
CONFIRM_SUBSTEPS = 8000            # the largest stable dt found, run 4x longer at 0.99 of it


# ----------------------------------------------------------------------------- bonded box
def energy_trial(world, dt, v0, w0, substeps=TRIAL_SUBSTEPS, check_every=CHECK_EVERY,
                 growth=STABLE_GROWTH):
    """Run `substeps` substeps of `dt` (bypassing the solver's own choice) from the rest state
    with velocities v0, spins w0; (stable, max E / E0, substeps run, seconds). E = kinetic +
    elastic (gravity is off in these worlds)."""
    world.reset()
    world.set_state(v=v0, w=w0)
    world.substep(dt, 0.0, 0.0)
    s = world.stats()
    e0 = s.kinetic_energy + s.elastic_energy
    t, done, worst = dt, 1, 1.0
    ti.sync()
    start = time.perf_counter()
    while done < substeps:
        for _ in range(min(check_every, substeps - done)):
            world.substep(dt, t, 0.0)
            t += dt
            done += 1
        s = world.stats()
        ratio = (s.kinetic_energy + s.elastic_energy) / e0
        if not math.isfinite(ratio) or ratio > growth:
            return False, ratio, done, time.perf_counter() - start
        worst = max(worst, ratio)
    return True, worst, done, time.perf_counter() - start


def bisect_ratio(trial, lo, hi, iterations):
    """Geometric bisection of the largest f in [lo, hi] for which trial(f) is True; returns
    (lo, hi, trials) with trial(lo) True and trial(hi) False (lo = the range's low end, or
    hi = its high end, when the answer lies outside)."""
    trials = []
    ok_lo = trial(lo)
    trials.append((lo, ok_lo))
    if not ok_lo:
        return 0.0, lo, trials
    ok_hi = trial(hi)
    trials.append((hi, ok_hi))
    if ok_hi:
        return hi, float("inf"), trials
    for _ in range(iterations):
        mid = math.sqrt(lo * hi)
        ok = trial(mid)
        trials.append((mid, ok))
        if ok:
            lo = mid
        else:
            hi = mid
    return lo, hi, trials


def stable_dt_cases():
    """(case name, knob, value, material changes) of the stable-dt rows."""
    base = SCENE.material
    cases = []
    for e_scale in (0.1, 1.0, 10.0):
        for rho_scale in (0.1, 1.0, 10.0):
            changes = dict(youngs_modulus=base.youngs_modulus * e_scale, density=base.density * rho_scale)
            cases.append((f"E x{e_scale:g}, rho x{rho_scale:g}", "youngs_modulus/density",
                          changes["youngs_modulus"] / changes["density"], changes))
    for zeta in (0.0, 0.2, 0.5, 1.0):
        cases.append((f"bond damping {zeta:g}", "bond_damping_ratio", zeta, dict(bond_damping_ratio=zeta)))
    for ratio in (0.25, 4.0):
        cases.append((f"shear ratio {ratio:g}", "shear_ratio", ratio, dict(shear_ratio=ratio)))
    return cases


def measure_stable_dt(changes, packing=None, iterations=BISECT_ITERATIONS, substeps=TRIAL_SUBSTEPS,
                      confirm=True):
    """Bisect the largest stable dt of the stable-dt box with the wall's material changed by
    `changes` (bonds unbreakable); a dict of the measurement."""
    packing = packing if packing is not None else box_packing(STABLE_BOX, STABLE_SPACING)
    material = dataclasses.replace(SCENE.material, **UNBREAKABLE, **changes)
    world = World(packing, material, SolverConfig(gravity=(0.0, 0.0, 0.0), ground=False))
    v0, w0 = perturbation(world.n_elements)
    ms = []

    def trial(f):
        ok, _, done, seconds = energy_trial(world, f * world.dt_limit, v0, w0, substeps)
        ms.append(1e3 * seconds / max(done - 1, 1))
        return ok
    started = time.perf_counter()
    lo, hi, trials = bisect_ratio(trial, *BISECT_RANGE, iterations)
    # the bound itself, run rather than read off the bracket: a tight bound lies within the
    # bracket's 0.1%, where lo may fall either side of 1
    at_bound = trial(1.0)
    spectral = world.model.step_limit_with("spectral")  # the exact linear limit, for comparison
    at_spectral = trial(spectral / world.dt_limit)
    confirmed = None
    if confirm and lo > 0:
        confirmed, worst, _, _ = energy_trial(world, 0.99 * lo * world.dt_limit, v0, w0, CONFIRM_SUBSTEPS)
    measured = lo * world.dt_limit
    return {"elements": world.n_elements, "bonds": world.n_bonds,
            "youngs_modulus": material.youngs_modulus, "density": material.density,
            "bond_damping_ratio": material.bond_damping_ratio, "shear_ratio": material.shear_ratio,
            "dt_limit": world.dt_limit, "dt_max": world.dt_max, "dt_safety": world.solver.dt_safety,
            "dt_measured": measured, "dt_bracket": [lo * world.dt_limit, hi * world.dt_limit],
            "measured_over_limit": lo, "measured_over_limit_bracket": [lo, hi],
            "measured_over_dt_max": measured / world.dt_max,
            "safe": bool(at_bound), "within_2x": lo <= 2.0, "dt_max_safe": measured >= world.dt_max,
            "spectral_limit": spectral, "measured_over_spectral": measured / spectral,
            "stable_at_spectral": bool(at_spectral),
            "omega_max": world.model.omega_max, "gamma_max": world.model.gamma_max,
            "confirmed_4x_longer_at_0.99": confirmed, "substeps_per_trial": substeps,
            "trials": [[round(f, 6), ok] for f, ok in trials],
            "ms_per_substep": ms, "seconds": time.perf_counter() - started}


ENERGY_SUBSTEPS = 10_000
ENERGY_EVERY = 500
ENERGY_STEPS = (("gershgorin", 1.0), ("spectral", 0.8), ("spectral", 0.9), ("spectral", 1.0))
"""(solver.step_bound, dt_safety) of the energy-error rows."""
ENERGY_LATTICE = ((6, 5, 4), 0.05)
"""(shape, spacing m) of the energy test's lattice."""


def undamped_lattice(solver):
    """The energy test's body (tests/test_physics.py): a 6 x 5 x 4 lattice of 5 cm cubes of the
    default material, bonds undamped and unbreakable, moving in a smooth shear-and-spin field
    plus a drift (strains ~1e-4, well below any break) with small random spins."""
    shape, spacing = ENERGY_LATTICE
    world = World(lattice(shape, spacing), MaterialConfig(bond_damping_ratio=0.0, **UNBREAKABLE), solver)
    x = world.read_state()["x"]
    rel = x - x.mean(0)
    v = 0.01 * np.stack([rel[:, 1], -rel[:, 0] + rel[:, 2], 0.5 * rel[:, 1]], 1) / spacing
    v += np.array([0.02, -0.01, 0.005])
    w = np.random.default_rng(1).normal(0.0, 0.01, (len(rel), 3))
    world.set_state(v=v.astype(np.float32), w=w.astype(np.float32))
    return world


def energy_error(world, substeps=ENERGY_SUBSTEPS, every=ENERGY_EVERY):
    """Largest |E / E0 - 1| over `substeps` substeps of world.dt_max from the current state (E =
    kinetic + elastic, E0 after the first substep, sampled every `every`). The update keeps a
    modified energy, so this error is a bounded oscillation, largest in the fastest modes."""
    dt = world.dt_max

    def run(count):
        for _ in range(count):
            world.substep(dt, world.time, 0.0)
            world.time += dt
    run(1)
    s = world.stats()
    e0, worst = s.kinetic_energy + s.elastic_energy, 0.0
    for done in range(1, substeps, every):
        run(min(every, substeps - done))
        s = world.stats()
        worst = max(worst, abs((s.kinetic_energy + s.elastic_energy) / e0 - 1.0))
    return worst


def energy_errors(packing=None):
    """The price of a step near the limit, at each of ENERGY_STEPS: `energy_error` of the
    stable-dt box, undamped and unbreakable, from the bisection's perturbation (random
    velocities and spins), and of the energy test's lattice (`undamped_lattice`)."""
    packing = packing if packing is not None else box_packing(STABLE_BOX, STABLE_SPACING)
    material = dataclasses.replace(SCENE.material, **UNBREAKABLE, bond_damping_ratio=0.0)
    rows = []
    for bound, safety in ENERGY_STEPS:
        solver = SolverConfig(gravity=(0.0, 0.0, 0.0), ground=False, step_bound=bound, dt_safety=safety)
        box = World(packing, material, solver)
        v0, w0 = perturbation(box.n_elements)
        box.set_state(v=v0, w=w0)
        lattice_world = undamped_lattice(solver)
        rows.append({"step_bound": bound, "dt_safety": safety, "substeps": ENERGY_SUBSTEPS,
                     "box_dt": box.dt_max, "box_energy_error": energy_error(box),
                     "lattice_dt": lattice_world.dt_max, "lattice_energy_error": energy_error(lattice_world)})
    return rows


# ----------------------------------------------------------------------------- contacts
def contact_cases():
    return [("one sphere bouncing, e = 0.3", 1, 0.3), ("one sphere bouncing, e = 0.9", 1, 0.9),
            ("100-sphere pile, e = 0.3", 100, 0.3), ("100-sphere pile, e = 0.9", 100, 0.9)]


def contact_trial(world, dt, duration):
    """Energy (kinetic + elastic + gravity) over `duration` s at substep dt from the rest
    state: (max E / E0, substeps, seconds)."""
    world.reset()
    world.substep(dt, 0.0, 0.0)
    e0, _ = mechanical_energy(world)
    t, worst, steps = dt, 1.0, int(duration / dt)
    ti.sync()
    start = time.perf_counter()
    for k in range(1, steps, 50):
        for _ in range(min(50, steps - k)):
            world.substep(dt, t, 0.0)
            t += dt
        e, _ = mechanical_energy(world)
        worst = max(worst, e / e0)
        if not math.isfinite(worst) or worst > 100.0:
            break
    return worst, steps, time.perf_counter() - start


def measure_contact_dt(count, restitution, iterations=8):
    """Largest dt at which `count` unbonded spheres (r = 5 cm, the wall's material) dropped onto
    the ground keep their energy within ENERGY_MARGIN of the start."""
    radius = 0.05
    pos = np.array([[0.0, 0.3, 0.0]]) if count == 1 else pile_positions(count, radius, bottom=0.5)
    duration = 0.6 if count == 1 else 0.8
    material = dataclasses.replace(SCENE.material, restitution=restitution)
    world = World(loose_spheres(pos, radius), material, SolverConfig())
    ms, worst_at = [], {}

    def trial(f):
        worst, steps, seconds = contact_trial(world, f * world.dt_limit, duration)
        ms.append(1e3 * seconds / steps)
        worst_at[f] = worst
        return worst <= 1.0 + ENERGY_MARGIN
    lo, hi, trials = bisect_ratio(trial, 1.0 / 32.0, 2.0, iterations)
    at_dt_max = contact_trial(world, world.dt_max, duration)[0]
    return {"elements": count, "restitution": restitution,
            "contact_damping_ratio": material.contact_damping_ratio,
            "dt_limit": world.dt_limit, "dt_max": world.dt_max,
            "dt_measured": lo * world.dt_limit, "measured_over_limit": lo,
            "measured_over_limit_bracket": [lo, hi], "measured_over_dt_max": lo * world.dt_limit / world.dt_max,
            "safe": lo >= 1.0, "within_2x": lo <= 2.0, "energy_ratio_at_dt_max": at_dt_max,
            "trials": [[round(f, 6), ok, worst_at.get(f)] for f, ok in trials],
            "duration_s": duration, "ms_per_substep": ms}
