"""`python main.py bench stress`: the stable time step measured against the solver's bound,
violent inputs, and a long soak of the `wall` scene.

Sections (each measurement runs in a fresh subprocess, `python -m bench.stress WORKER ...`, so
that a diverging or crashing case cannot take the others with it, and resident memory belongs
to one configuration):

- stable_dt: a jittered box packing (1.0 x 0.8 x 0.4 m at 0.1 m: 320 elements, 1835 bonds) of
  the wall's material with unbreakable bonds, gravity and ground off, a small random velocity
  and spin. The largest dt whose total energy (kinetic + elastic) stays within STABLE_GROWTH x
  its initial value over TRIAL_SUBSTEPS substeps is bisected (geometrically) and compared with
  the solver's bound World.dt_limit (bonds.stable_step of the Gershgorin frequency and damping
  bounds; it must be safe, measured >= bound, and within 2x, measured <= 2 bound). Knobs:
  Young's modulus x {0.1, 1, 10} times density x {0.1, 1, 10}, the bond damping ratio, the
  shear ratio.
- contact_dt: the same bisection for contact-only bodies (one sphere bouncing, a pile of 100),
  with energy (kinetic + elastic + gravity) allowed ENERGY_MARGIN above its start.
- violent: the `wall` scene (as built for `render`: settled, crushing and dust on) hit at 1x,
  10x and 100x its ball's speed, a ball inside it at t = 0, capacities exceeded, a NaN written
  into one element, a dt above the stable limit; a 100-element pile dropped from 2 m; 216
  elements packed at 50 % overlap; zero-thickness meshes given to the CLI. Each either runs with
  bounded energy (never above ENERGY_MARGIN over its t = 0 value: input kinetic + initial elastic
  + gravity potential) and finite state, or stops with a clear one-sentence error.
- soak: the `wall` scene for --frames frames (default 20,000; `STRESS_FRAMES` in the environment
  when main.py does not pass --frames), each frame a display frame of 1/30 s capped at
  SOAK_SUBSTEPS substeps (slow motion, as the window does when it runs behind), dust stepped
  every frame, a ball thrown at a random point every SOAK_THROW_EVERY frames and the scene
  reset every SOAK_RESET_EVERY frames; the NaN guard runs every frame (World.advance), resident
  memory (VmRSS) is sampled from the end of a warm-up cycle to the end.

The case builders and runners below are shared with tests/test_stress.py, which runs the
small versions (size="small") of the same cases.
"""
import argparse
import datetime
import json
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time

import numpy as np

from bench import machine_name, note

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "bench", "results")
FRAME_DT = 1.0 / 30.0

STABLE_GROWTH = 2.0        # a trial is stable when E(t) <= this x E(0) throughout
TRIAL_SUBSTEPS = 2000
CHECK_EVERY = 250
BISECT_RANGE = (1.0 / 16.0, 4.0)   # x dt_limit
BISECT_ITERATIONS = 12             # geometric: the bracket ends up 0.1 % wide
CONFIRM_SUBSTEPS = 8000            # the largest stable dt found, run 4x longer at 0.99 of it
ENERGY_MARGIN = 0.05       # violent inputs: E(t) <= (1 + margin) E(0)
UNBREAKABLE = dict(tensile_strain_limit=1e3, shear_strain_limit=1e3, bending_angle_limit=1e3,
                   twist_angle_limit=1e3)
STABLE_BOX = (1.0, 0.8, 0.4)
STABLE_SPACING = 0.1
SOAK_FRAMES = 20_000
SOAK_SUBSTEPS = 6
SOAK_THROW_EVERY = 50
SOAK_RESET_EVERY = 500
SOAK_SAMPLE_EVERY = 100
SOAK_RSS_LIMIT_MB = 5.0
WORKER_TIMEOUT_S = 3 * 3600
ELEMENT_NAMED = re.compile(r"\b(element|projectile|debris piece) (\d+)\b")


# ----------------------------------------------------------------------------- helpers
def rss_mb() -> float:
    """Resident memory of this process now (VmRSS), MB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def spread(values):
    values = list(values)
    if not values:
        return {"median": float("nan"), "min": float("nan"), "max": float("nan")}
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def box_packing(extents, spacing, seed=0):
    """A jittered packing of a box standing on the ground (cached like the scenes')."""
    from bench.sim import box_mesh
    from ti_sim.build import CACHE_DIR
    from ti_sim.packing import pack_mesh
    return pack_mesh(box_mesh(*extents), spacing, seed=seed, with_pieces=False,
                     cache_dir=os.path.join(CACHE_DIR, "packing"))


def pile_positions(count=100, radius=0.05, bottom=2.0, seed=0):
    """`count` spheres in a loose heap (5 x 4 x 5 grid at 2.2 r, jittered by 5 % of r) whose
    lowest centres are at `bottom` m."""
    rng = np.random.default_rng(seed)
    shape = (5, 4, math.ceil(count / 20))
    grid = np.stack(np.meshgrid(*(np.arange(s) for s in shape), indexing="ij"), -1).reshape(-1, 3)[:count]
    centre = (np.asarray(shape) - 1) / 2.0
    pos = (grid - [centre[0], 0.0, centre[2]]) * 2.2 * radius + [0.0, bottom, 0.0]
    return pos + rng.uniform(-0.05 * radius, 0.05 * radius, pos.shape)


def overlap_lattice(shape=(6, 6, 6), radius=0.05, overlap=0.5, bottom=1.0):
    """Spheres on a cubic lattice whose neighbours overlap by `overlap` x r: centres
    (2 - overlap) r apart."""
    step = (2.0 - overlap) * radius
    grid = np.stack(np.meshgrid(*(np.arange(s) for s in shape), indexing="ij"), -1).reshape(-1, 3)
    centre = (np.asarray(shape) - 1) / 2.0
    return (grid - [centre[0], 0.0, centre[2]]) * step + [0.0, bottom, 0.0]


def mechanical_energy(world):
    """(E, stats): kinetic + elastic + gravity potential above y = 0 of the elements and the
    active projectiles, J (World.stats gives the elements'; the balls' potential is added)."""
    s = world.stats()
    g = world.gravity.to_numpy().astype(np.float64)
    active = world.proj_active.to_numpy().astype(bool)
    x = world.proj_x.to_numpy()[active].astype(np.float64)
    m = world.proj_mass.to_numpy()[active].astype(np.float64)
    ball_potential = float(-(m[:, None] * x * g).sum()) if len(m) else 0.0
    return s.kinetic_energy + s.elastic_energy + s.gravity_energy + ball_potential, s


def state_finite(world) -> bool:
    s = world.state()
    return bool(all(np.isfinite(s[k]).all() for k in ("x", "v", "q", "w"))
                and np.isfinite(s["proj_x"][s["proj_active"] != 0]).all())


def dust_finite(dust) -> bool:
    if dust is None:
        return True
    return bool(np.isfinite(dust.density.to_numpy()).all() and np.isfinite(dust.velocity.to_numpy()).all())


def first_substep(world):
    """One substep at dt_max, so that World.stats holds the energies of the t = 0 state."""
    world.substep(world.dt_max, world.time, 0.0)
    world.time += world.dt_max


# ----------------------------------------------------------------------------- stable dt
def perturbation(n, seed=0, speed=1e-3, spin=1e-2):
    rng = np.random.default_rng(seed)
    return (rng.normal(0.0, speed, (n, 3)).astype(np.float32),
            rng.normal(0.0, spin, (n, 3)).astype(np.float32))


def energy_trial(world, dt, v0, w0, substeps=TRIAL_SUBSTEPS, check_every=CHECK_EVERY,
                 growth=STABLE_GROWTH):
    """Run `substeps` substeps of `dt` (bypassing the solver's own choice) from the rest state
    with velocities v0, spins w0; (stable, max E / E0, substeps run, seconds). E = kinetic +
    elastic (gravity is off in these worlds)."""
    import taichi as ti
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
    from scenes.wall import SCENE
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
    import dataclasses
    from scenes.wall import SCENE
    from ti_sim.config import SolverConfig
    from ti_sim.world import World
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
            "safe": lo >= 1.0, "within_2x": lo <= 2.0, "dt_max_safe": measured >= world.dt_max,
            "omega_max": world.omega_max, "gamma_max": world.gamma_max,
            "confirmed_4x_longer_at_0.99": confirmed, "substeps_per_trial": substeps,
            "trials": [[round(f, 6), ok] for f, ok in trials],
            "ms_per_substep": ms, "seconds": time.perf_counter() - started}


def contact_cases():
    return [("one sphere bouncing, e = 0.3", 1, 0.3), ("one sphere bouncing, e = 0.9", 1, 0.9),
            ("100-sphere pile, e = 0.3", 100, 0.3), ("100-sphere pile, e = 0.9", 100, 0.9)]


def contact_trial(world, dt, duration):
    """Energy (kinetic + elastic + gravity) over `duration` s at substep dt from the rest
    state: (max E / E0, substeps, seconds)."""
    import taichi as ti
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
    import dataclasses
    from scenes.wall import SCENE
    from ti_sim.config import SolverConfig
    from ti_sim.world import World
    radius = 0.05
    pos = np.array([[0.0, 0.3, 0.0]]) if count == 1 else pile_positions(count, radius, bottom=0.5)
    duration = 0.6 if count == 1 else 0.8
    material = dataclasses.replace(SCENE.material, restitution=restitution)
    from ti_sim.packing import loose_spheres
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


# ----------------------------------------------------------------------------- violent cases
def wall_world(size, crush=None, solver_changes=None):
    """(world, dust, ball radius, wall half thickness) for the violent cases: `full` is the
    `wall` scene as `render` builds it (3,000 elements, settled, crushing and dust on);
    `small` is a 1.0 x 1.0 x 0.3 m box of the same material, spacing and anchoring (300
    elements), crushing on, no dust, not settled."""
    import dataclasses
    from scenes import get_scene
    from ti_sim.config import replace
    from ti_sim.world import World
    scene = get_scene("wall")
    solver = replace(scene.solver, **(solver_changes or {}))
    crush = crush if crush is not None else scene.crush
    if size == "full":
        from ti_sim.build import build_simulation
        from scenes.wall import THICKNESS
        scene = dataclasses.replace(scene, solver=solver, crush=crush, projectiles=())
        world = build_simulation(scene).world
        return world, world.dust, get_scene("wall").projectiles[0].radius, THICKNESS / 2
    packing = box_packing((1.0, 1.0, 0.3), scene.spacing)
    world = World(packing, scene.material, solver, kinematic=scene.anchored(packing.positions),
                  crush=crush)
    return world, None, 0.15, 0.15


def ball_for(size, speed_factor=1.0, radius=None, inside=False, gap=0.05):
    """The wall's ball (steel, 8 m/s along +z, slightly upward) x speed_factor, starting `gap`
    in front of the face (or at the wall's mid-plane when inside)."""
    from scenes.wall import SCENE
    from ti_sim.config import Projectile
    aim = SCENE.projectiles[0]
    radius = radius if radius is not None else (aim.radius if size == "full" else 0.15)
    x, y = (aim.position[0], aim.position[1]) if size == "full" else (0.0, 0.5)
    half = 0.15
    z = 0.0 if inside else -(half + radius + gap)
    velocity = (0.0, 0.0, 0.0) if inside else tuple(speed_factor * c for c in aim.velocity)
    return Projectile(position=(x, y, z), velocity=velocity, radius=radius, density=aim.density)


def run_frames(world, frames, dust=None, max_substeps=None, before_frame=None, stop_when=None):
    """Advance `frames` display frames (dust stepped after each, as Shot.step does), tracking
    the mechanical energy; a SimulationError or ConfigError ends the run and is recorded."""
    import taichi as ti
    from ti_sim.config import ConfigError, SimulationError
    record = {"frames_run": 0, "error": None, "error_type": None, "ms_per_frame": [],
              "energy": [], "substeps": []}
    try:
        first_substep(world)
    except SimulationError as err:
        record.update(error=str(err), error_type="SimulationError")
        return record
    e_in, s0 = mechanical_energy(world)
    record.update(energy_in=e_in, kinetic_in=s0.kinetic_energy, elastic_in=s0.elastic_energy,
                  gravity_in=e_in - s0.kinetic_energy - s0.elastic_energy)
    for f in range(frames):
        if before_frame is not None:
            before_frame(f)
        start = time.perf_counter()
        try:
            before = world.time
            record["substeps"].append(world.advance(FRAME_DT, max_substeps=max_substeps))
            if dust is not None and dust.has_dust():
                dust.mark_solids(world)
                dust.step(world.time - before)
            ti.sync()
        except (SimulationError, ConfigError) as err:
            record.update(error=str(err), error_type=type(err).__name__, error_frame=f)
            break
        record["ms_per_frame"].append(1e3 * (time.perf_counter() - start))
        e, _ = mechanical_energy(world)
        record["energy"].append(e)
        record["frames_run"] = f + 1
        if stop_when is not None and stop_when(world):
            break
    return record


def summarise(record, world, dust=None):
    """Outcome of a violent run: 'stopped' (a clear error), 'bounded', 'energy grew' or
    'non-finite (silent)', with the energy ratio and the totals."""
    s = world.stats()
    energies = [e for e in record["energy"] if math.isfinite(e)]
    e_in = record.get("energy_in", float("nan"))
    worst = max(energies) / e_in if energies and e_in > 0 else float("nan")
    finite = state_finite(world)
    nonfinite_energy = len(energies) != len(record["energy"])
    if record["error"] is not None:
        outcome = "stopped"
    elif not finite or nonfinite_energy or not dust_finite(dust):
        outcome = "non-finite (silent)"
    elif worst <= 1.0 + ENERGY_MARGIN:
        outcome = "bounded"
    else:
        outcome = "energy grew"
    named = ELEMENT_NAMED.search(record["error"] or "")
    ms = spread(record["ms_per_frame"])
    out = {"outcome": outcome, "passes": outcome in ("bounded", "stopped"),
           "message": record["error"], "error_type": record["error_type"],
           "names_index": bool(named), "named": named.group(0) if named else None,
           "frames_run": record["frames_run"], "ms_per_frame": ms["median"],
           "ms_spread": [ms["min"], ms["max"]], "max_energy_ratio": worst,
           "energy_in": e_in, "kinetic_in": record.get("kinetic_in"), "elastic_in": record.get("elastic_in"),
           "energy_end": record["energy"][-1] if record["energy"] else None,
           "state_finite": finite, "dust_finite": dust_finite(dust),
           "substeps_per_frame": record["substeps"][0] if record["substeps"] else None,
           "elements": world.n_elements, "bonds": world.n_bonds, "bonds_intact": s.bonds_intact,
           "bonds_broken": int(sum(s.bonds_broken.values())), "grid_overflow": s.grid_overflow,
           "elements_alive": s.elements_alive}
    if world.crushing:
        balance = s.mass_elements + s.mass_debris + s.mass_dust
        out.update(elements_crushed=s.elements_crushed, debris_alive=s.debris_alive,
                   debris_overflow=s.debris_overflow, mass_elements=s.mass_elements,
                   mass_debris=s.mass_debris, mass_dust=s.mass_dust, total_mass=world.total_mass,
                   mass_balance_error=(balance - world.total_mass) / world.total_mass)
    return out


def case_impact(size, factor, frames=None):
    world, dust, radius, half = wall_world(size)
    ball = ball_for(size, factor)
    world.throw(ball)
    frames = frames or (20 if size == "full" else 8)
    record = run_frames(world, frames, dust)
    out = summarise(record, world, dust)
    s = world.state()
    v_end = s["proj_v"][0].astype(np.float64)
    v_in = np.asarray(ball.velocity, np.float64)
    speeds = np.linalg.norm(s["v"].astype(np.float64), axis=1)
    out.update(ball_speed_in=float(np.linalg.norm(v_in)), ball_speed_out=float(np.linalg.norm(v_end)),
               ball_momentum_lost=float(1.0 - v_end @ v_in / (v_in @ v_in)),
               ball_z_end=float(s["proj_x"][0][2]), elements_moving=int((speeds > 1.0).sum()),
               element_speed_max=float(speeds.max()))
    # a hit breaks bonds and sets elements moving; tunnelling would leave the wall untouched
    out["hit"] = out["bonds_broken"] > 0 and out["elements_moving"] > 0 and out["ball_momentum_lost"] > 0.0
    out["passed_through"] = out["ball_z_end"] > half + radius
    out["tunnelled_silently"] = out["passed_through"] and not out["hit"]
    return out


def case_pile(size, frames=None):
    from scenes.wall import SCENE
    from ti_sim.config import SolverConfig
    from ti_sim.world import World
    from ti_sim.packing import loose_spheres
    world = World(loose_spheres(pile_positions(100, 0.05, 2.0), 0.05), SCENE.material, SolverConfig())
    record = run_frames(world, frames or (60 if size == "full" else 36))
    out = summarise(record, world)
    speeds = np.linalg.norm(world.state()["v"].astype(np.float64), axis=1)
    out.update(dt=world.dt_max, dt_limit=world.dt_limit, element_speed_max_end=float(speeds.max()),
               highest_element_end=float(world.state()["x"][:, 1].max()),
               impact_speed=math.sqrt(2 * 9.81 * (2.0 - 0.05)))
    return out


def case_overlap(size, frames=None):
    from scenes.wall import SCENE
    from ti_sim.config import SolverConfig
    from ti_sim.world import World
    shape = (6, 6, 6) if size == "full" else (5, 4, 5)
    from ti_sim.packing import loose_spheres
    world = World(loose_spheres(overlap_lattice(shape, 0.05, 0.5, 1.0), 0.05), SCENE.material, SolverConfig())
    record = run_frames(world, frames or (30 if size == "full" else 12))
    out = summarise(record, world)
    speeds = np.linalg.norm(world.state()["v"].astype(np.float64), axis=1)
    out.update(overlap_of_radius=0.5, element_speed_max_end=float(speeds.max()), dt=world.dt_max)
    return out


def case_inside(size, frames=None):
    world, dust, radius, half = wall_world(size)
    world.throw(ball_for(size, inside=True))
    record = run_frames(world, frames or (20 if size == "full" else 8), dust)
    out = summarise(record, world, dust)
    speeds = np.linalg.norm(world.state()["v"].astype(np.float64), axis=1)
    out.update(element_speed_max_end=float(speeds.max()), elements_moving=int((speeds > 1.0).sum()))
    return out


def case_debris_capacity(size, capacity=None, frames=None):
    import dataclasses
    from scenes.wall import SCENE
    capacity = capacity or (16 if size == "full" else 4)
    world, dust, radius, half = wall_world(size, crush=dataclasses.replace(SCENE.crush, debris_capacity=capacity))
    # small: the 0.15 m ball needs 10x the speed to crush elements of the small wall
    world.throw(ball_for(size, 1.0 if size == "full" else 10.0))
    record = run_frames(world, frames or (15 if size == "full" else 6), dust)
    out = summarise(record, world, dust)
    out["debris_capacity"] = capacity
    return out


def case_grid_capacity(size, name="cell_capacity", capacity=2, frames=None):
    world, dust, radius, half = wall_world(size, solver_changes={name: capacity})
    world.throw(ball_for(size, 1.0 if size == "full" else 3.0))
    record = run_frames(world, frames or (15 if size == "full" else 6), dust)
    out = summarise(record, world, dust)
    out[name] = capacity
    return out


def case_break_log(size, capacity=8, frames=None):
    world, dust, radius, half = wall_world(size, solver_changes={"break_log_capacity": capacity})
    world.throw(ball_for(size, 1.0 if size == "full" else 3.0))
    record = run_frames(world, frames or (15 if size == "full" else 6), dust)
    out = summarise(record, world, dust)
    log = world.break_log()
    out.update(break_log_capacity=capacity, log_count=log["count"], log_truncated=log["truncated"],
               log_entries=len(log["bond"]),
               log_modes_valid=all(m in ("tension", "shear", "bending", "twist", "crush") for m in log["mode"]))
    return out


def case_nan_injected(size, at_frame=2, frames=None):
    world, dust, radius, half = wall_world(size)
    rest = world.rest_position.to_numpy()
    free = np.flatnonzero(world.kinematic.to_numpy() == 0)
    target = np.asarray([0.0, 1.25 if size == "full" else 0.5, 0.0])
    victim = int(free[np.argmin(np.linalg.norm(rest[free] - target, axis=1))])

    def inject(f):
        if f == at_frame:
            v = world.v.to_numpy()
            v[victim] = (np.nan, 0.0, 0.0)
            world.set_state(v=v)
    record = run_frames(world, frames or (at_frame + 4), dust, before_frame=inject)
    out = summarise(record, world, dust)
    nonfinite = ~np.isfinite(world.state()["v"]).all(1)
    out.update(victim=victim, injected_at_frame=at_frame, detected_at_frame=record.get("error_frame"),
               detected_within_one_frame=record.get("error_frame") == at_frame,
               names_victim=bool(out["named"] == f"element {victim}"),
               elements_nonfinite_when_stopped=int(nonfinite.sum()))
    return out


def case_dt_over_limit(size, factor=1.5, frames=None, breakable=True):
    """dt_max set to factor x dt_limit behind the solver's back (World refuses such a solver.dt
    with ConfigError). breakable: the wall (its bonds can break); else the stable-dt box with
    unbreakable bonds, gravity and ground off and the small random velocity of stable_dt. The
    guard must stop a run that diverges with a sentence."""
    if breakable:
        world, dust, radius, half = wall_world(size)
    else:
        import dataclasses
        from scenes.wall import SCENE
        from ti_sim.config import SolverConfig
        from ti_sim.world import World
        dust = None
        world = World(box_packing(STABLE_BOX, STABLE_SPACING),
                      dataclasses.replace(SCENE.material, **UNBREAKABLE),
                      SolverConfig(gravity=(0.0, 0.0, 0.0), ground=False))
        v0, w0 = perturbation(world.n_elements)
        world.set_state(v=v0, w=w0)
    world.dt_max = factor * world.dt_limit
    record = run_frames(world, frames or (20 if size == "full" else 10), dust)
    out = summarise(record, world, dust)
    e_in = record.get("energy_in", float("nan"))
    speeds = np.linalg.norm(world.state()["v"].astype(np.float64), axis=1)
    out.update(dt_factor=factor, dt=world.dt_max, dt_limit=world.dt_limit, breakable=breakable,
               detected_at_frame=record.get("error_frame"), element_speed_max=float(np.nanmax(speeds)),
               # frames that ended finite but with energy far above the input: silent divergence
               frames_energy_above_2x_before_stop=int(sum(e > 2.0 * e_in for e in record["energy"])))
    return out


def case_damped_material(size, zeta=0.3, frames=None):
    """The wall's material with bond_damping_ratio zeta at the solver's own dt (dt_max), no
    ball: bonds that break here break from the integrator, not from any load."""
    import dataclasses
    from scenes import get_scene
    from ti_sim.world import World
    scene = get_scene("wall")
    material = dataclasses.replace(scene.material, bond_damping_ratio=zeta)
    if size == "full":
        from ti_sim.build import build_simulation
        world = build_simulation(dataclasses.replace(scene, material=material, projectiles=())).world
        dust = world.dust
    else:
        packing = box_packing((1.0, 1.0, 0.3), scene.spacing)
        world = World(packing, material, scene.solver, kinematic=scene.anchored(packing.positions),
                      crush=scene.crush)
        dust = None
    record = run_frames(world, frames or (20 if size == "full" else 10), dust)
    out = summarise(record, world, dust)
    out.update(bond_damping_ratio=zeta, dt=world.dt_max, dt_limit=world.dt_limit)
    return out


def zero_thickness_meshes(folder):
    """Zero-thickness meshes as OBJ files in `folder`: {name: path}."""
    meshes = {
        # one open square (4 open edges)
        "open plane": ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\n"),
        # both sides of the square, sharing vertices: closed, zero volume
        "double-sided sheet": ("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nf 1 2 3\nf 1 3 4\nf 1 3 2\nf 1 4 3\n"),
        # a box of zero thickness (top and bottom faces coincide)
        "flat box": ("".join(f"v {x} {y} 0\n" for _ in range(2) for x, y in ((0, 0), (1, 0), (1, 1), (0, 1)))
                     + "f 1 3 2\nf 1 4 3\nf 5 6 7\nf 5 7 8\nf 1 2 6\nf 1 6 5\nf 2 3 7\nf 2 7 6\n"
                       "f 3 4 8\nf 3 8 7\nf 4 1 5\nf 4 5 8\n"),
    }
    paths = {}
    for name, text in meshes.items():
        path = os.path.join(folder, name.replace(" ", "_").replace("-", "_") + ".obj")
        with open(path, "w") as f:
            f.write(text)
        paths[name] = path
    return paths


def cli_zero_thickness(path, timeout=300):
    """`main.py render --mesh path` for one frame: (returncode, stderr lines, seconds)."""
    out = os.path.join(tempfile.mkdtemp(prefix="stress-cli-"), "out.mp4")
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    start = time.perf_counter()
    done = subprocess.run([sys.executable, os.path.join(ROOT, "main.py"), "render", "--mesh", path,
                           "--frames", "1", "--res", "64x36", "--out", out],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=timeout)
    lines = [line for line in done.stderr.splitlines() if line.strip() and not line.startswith("[Taichi]")]
    return done.returncode, lines, time.perf_counter() - start


def case_zero_thickness_packing():
    """build_packing on zero-volume trimesh objects (no CLI): the ConfigError sentence of each."""
    import trimesh
    from scenes import get_scene
    from ti_sim.build import build_packing
    from ti_sim.config import ConfigError
    scene = get_scene("wall")
    flat = trimesh.Trimesh(vertices=[[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]],
                           faces=[[0, 1, 2], [0, 2, 3], [0, 2, 1], [0, 3, 2]], process=False)
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    box.vertices[:, 2] = 0.0  # squashed flat: closed, zero volume
    results = {}
    for name, mesh in (("double-sided sheet", flat), ("squashed box", box)):
        try:
            build_packing(scene, mesh=mesh)
            results[name] = {"error": None}
        except ConfigError as err:
            results[name] = {"error": str(err)}
    return results


# ----------------------------------------------------------------------------- soak
def soak(frames=SOAK_FRAMES, size="full", substeps=SOAK_SUBSTEPS, throw_every=SOAK_THROW_EVERY,
         reset_every=SOAK_RESET_EVERY, sample_every=SOAK_SAMPLE_EVERY, seed=0, progress=None):
    """The soak: one warm-up cycle of `reset_every` frames, then `frames` frames; see the module
    docstring. Returns the measurements and the samples."""
    import taichi as ti
    from ti_sim.config import Projectile, SimulationError
    from scenes.wall import SCENE, WIDTH, HEIGHT
    world, dust, radius, half = wall_world(size)
    aim = SCENE.projectiles[0]
    rng = np.random.default_rng(seed)
    width, height = (WIDTH, HEIGHT) if size == "full" else (1.0, 1.0)
    counts = {"throws": 0, "resets": 0}
    # the energy the scene may hold: the wall at rest plus every ball thrown since the reset
    world.reset()
    first_substep(world)
    rest_energy = mechanical_energy(world)[0]
    budget = {"energy": rest_energy}
    gravity = float(-world.gravity.to_numpy()[1])

    def throw():
        x = rng.uniform(-0.4, 0.4) * width
        y = rng.uniform(0.25, 0.85) * height
        ball = Projectile(position=(float(x), float(y), -(half + radius + 0.05)),
                          velocity=aim.velocity, radius=radius, density=aim.density)
        world.throw(ball)
        budget["energy"] += ball.mass * (0.5 * float(np.dot(ball.velocity, ball.velocity)) + gravity * y)
        counts["throws"] += 1

    def reset():
        world.reset()
        if dust is not None:
            dust.clear()
        budget["energy"] = rest_energy
        counts["resets"] += 1

    def frame(k):
        if k % reset_every == 0:
            reset()
        if k % throw_every == 0:
            throw()
        before = world.time
        n = world.advance(FRAME_DT, max_substeps=substeps)
        if dust is not None and dust.has_dust():
            dust.mark_solids(world)
            dust.step(world.time - before)
        return n

    result = {"scene": "wall" if size == "full" else "small wall box (1.0 x 1.0 x 0.3 m)",
              "frames": frames, "warmup_frames": reset_every, "substeps_per_frame_cap": substeps,
              "throw_every": throw_every, "reset_every": reset_every, "dust": dust is not None,
              "elements": world.n_elements, "bonds": world.n_bonds, "dt": world.dt_max,
              "substeps_per_full_frame": world.substeps_for(FRAME_DT)[0], "error": None}
    start = time.perf_counter()
    for k in range(reset_every):  # warm-up: every kernel compiled, pools and caches touched
        frame(k)
    ti.sync()
    counts["throws"] = counts["resets"] = 0
    warm_s = time.perf_counter() - start
    samples = {"frame": [], "rss_mb": [], "energy": [], "energy_budget": [], "bonds_broken": [],
               "debris_alive": [], "elements_crushed": [], "seconds": []}
    rss_start = rss_mb()
    start = time.perf_counter()
    substeps_total, ms = 0, []
    last = start
    for k in range(frames):
        t0 = time.perf_counter()
        try:
            substeps_total += frame(k)
        except SimulationError as err:
            result["error"] = f"frame {k}: {err}"
            break
        if k % sample_every == sample_every - 1 or k == frames - 1:
            ti.sync()
            e, s = mechanical_energy(world)
            samples["frame"].append(k + 1)
            samples["rss_mb"].append(rss_mb())
            samples["energy"].append(e)
            samples["energy_budget"].append(budget["energy"])
            samples["bonds_broken"].append(int(sum(s.bonds_broken.values())))
            samples["debris_alive"].append(s.debris_alive)
            samples["elements_crushed"].append(s.elements_crushed)
            samples["seconds"].append(time.perf_counter() - start)
            if not (math.isfinite(e) and dust_finite(dust)):
                result["error"] = f"frame {k}: energy {e} or the dust is not finite (not caught by the guard)"
                break
            if progress is not None and time.perf_counter() - last > 30.0:
                last = time.perf_counter()
                progress(k + 1, frames, samples["rss_mb"][-1], time.perf_counter() - start)
        ms.append(1e3 * (time.perf_counter() - t0))
    ti.sync()
    wall_s = time.perf_counter() - start
    rss_end = rss_mb()
    frames_done = samples["frame"][-1] if samples["frame"] else 0
    slope = float("nan")
    if len(samples["frame"]) >= 3:
        slope = float(np.polyfit(samples["frame"], samples["rss_mb"], 1)[0] * 1000.0)
    m = spread(ms)
    ratios = [e / b for e, b in zip(samples["energy"], samples["energy_budget"])]
    result.update(rest_energy=rest_energy, max_energy_over_budget=max(ratios, default=float("nan")),
                  samples_energy_above_budget=int(sum(r > 1.0 + ENERGY_MARGIN for r in ratios)),
                  frames_done=frames_done, wall_s=wall_s, warmup_s=warm_s, substeps_total=substeps_total,
                  simulated_s=substeps_total * world.dt_max, throws=counts["throws"], resets=counts["resets"],
                  rss_start_mb=rss_start, rss_end_mb=rss_end, rss_growth_mb=rss_end - rss_start,
                  rss_max_mb=max(samples["rss_mb"], default=rss_end),
                  rss_slope_mb_per_1000_frames=slope, ms_per_frame=m["median"], ms_spread=[m["min"], m["max"]],
                  state_finite=state_finite(world), dust_finite=dust_finite(dust),
                  max_bonds_broken=max(samples["bonds_broken"], default=0),
                  max_debris_alive=max(samples["debris_alive"], default=0))
    return result, samples


# ----------------------------------------------------------------------------- workers
VIOLENT = {
    "impact 1x (8 m/s, reference)": lambda: case_impact("full", 1.0),
    "impact 10x (80 m/s)": lambda: case_impact("full", 10.0),
    "impact 100x (800 m/s)": lambda: case_impact("full", 100.0),
    "pile of 100 dropped from 2 m": lambda: case_pile("full"),
    "216 elements at 50% overlap": lambda: case_overlap("full"),
    "ball inside the wall at t = 0": lambda: case_inside("full"),
    "debris_capacity 16": lambda: case_debris_capacity("full", 16),
    "cell_capacity 2": lambda: case_grid_capacity("full", "cell_capacity", 2),
    "neighbor_capacity 4": lambda: case_grid_capacity("full", "neighbor_capacity", 4),
    "break_log_capacity 8": lambda: case_break_log("full", 8),
    "NaN written into one element": lambda: case_nan_injected("full"),
    "dt 1.5x dt_limit, wall": lambda: case_dt_over_limit("full", 1.5),
    "dt 1.5x dt_limit, unbreakable box": lambda: case_dt_over_limit("full", 1.5, breakable=False),
    "dt 3x dt_limit, unbreakable box": lambda: case_dt_over_limit("full", 3.0, breakable=False),
    "bond damping 0.05 (scene's), no ball": lambda: case_damped_material("full", 0.05),
    "bond damping 0.3, no ball, solver's dt": lambda: case_damped_material("full", 0.3),
}


def init_taichi(arch="cpu"):
    from bench.sim import init_taichi as init
    return init(arch)


def worker(name, arch, out, frames):
    arch = init_taichi(arch)
    started = time.perf_counter()
    if name == "stable_dt":
        packing = box_packing(STABLE_BOX, STABLE_SPACING)
        rows = []
        for case, knob, value, changes in stable_dt_cases():
            r = measure_stable_dt(changes, packing)
            r.update(case=case, knob=knob, value=value)
            rows.append(r)
            print(f"bench stress: stable dt, {case}: measured {r['measured_over_limit']:.3f} x dt_limit "
                  f"({r['dt_measured']:.3g} s vs {r['dt_limit']:.3g} s), {r['seconds']:.1f} s", file=sys.stderr, flush=True)
        result = {"rows": rows}
    elif name == "contact_dt":
        rows = []
        for case, count, restitution in contact_cases():
            r = measure_contact_dt(count, restitution)
            r.update(case=case)
            rows.append(r)
            print(f"bench stress: contact dt, {case}: measured {r['measured_over_limit']:.3f} x dt_limit, "
                  f"energy x{r['energy_ratio_at_dt_max']:.3g} at dt_max", file=sys.stderr, flush=True)
        result = {"rows": rows}
    elif name == "soak":
        def progress(k, total, rss, seconds):
            print(f"bench stress: soak frame {k}/{total}, RSS {rss:.1f} MB, {seconds:.0f} s",
                  file=sys.stderr, flush=True)
        summary, samples = soak(frames, progress=progress)
        result = {"summary": summary, "samples": samples}
    elif name == "zero_thickness":
        rows = {}
        folder = tempfile.mkdtemp(prefix="stress-meshes-")
        for mesh, path in zero_thickness_meshes(folder).items():
            rc, lines, seconds = cli_zero_thickness(path)
            rows[mesh] = {"returncode": rc, "stderr": lines, "seconds": seconds}
        result = {"cli": rows, "build_packing": case_zero_thickness_packing()}
    else:
        result = VIOLENT[name]()
    result["worker_s"] = time.perf_counter() - started
    result["arch"] = arch
    result["peak_rss_mb"] = peak_rss_mb()
    with open(out, "w") as f:
        json.dump(result, f, default=float)


def peak_rss_mb():
    import resource
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def worker_main(argv) -> int:
    parser = argparse.ArgumentParser(prog="python -m bench.stress")
    parser.add_argument("name")
    parser.add_argument("--out", required=True)
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--frames", type=int, default=SOAK_FRAMES)
    a = parser.parse_args(argv)
    worker(a.name, a.arch, a.out, a.frames)
    return 0


def run_worker(name, arch, frames=SOAK_FRAMES, tries=2):
    """One worker subprocess (again once if it fails: Taichi re-reads kernel source when it
    compiles, so an edit during the run can break that one run); (result or None, seconds, error)."""
    error = ""
    for attempt in range(tries):
        fd, out = tempfile.mkstemp(prefix="bench-stress-", suffix=".json")
        os.close(fd)
        started = time.perf_counter()
        try:
            done = subprocess.run([sys.executable, "-m", "bench.stress", name, "--out", out, "--arch", arch,
                                   "--frames", str(frames)], cwd=ROOT, stdout=subprocess.DEVNULL,
                                  stderr=None if name in ("stable_dt", "contact_dt", "soak") else subprocess.PIPE,
                                  text=True, timeout=WORKER_TIMEOUT_S)
            seconds = time.perf_counter() - started
            if done.returncode == 0:
                with open(out) as f:
                    result = json.load(f)
                if attempt:
                    result["retried_after"] = error
                return result, seconds, ""
            tail = (done.stderr or "").strip().splitlines()[-1:] or [f"exit code {done.returncode}"]
            error = f"exit code {done.returncode}: {tail[0][:300]}"
        except subprocess.TimeoutExpired:
            seconds, error = time.perf_counter() - started, f"timed out after {WORKER_TIMEOUT_S} s"
        finally:
            if os.path.exists(out):
                os.unlink(out)
        note(f"bench stress: worker {name!r} failed ({error})" + ("; retrying once" if attempt + 1 < tries else ""))
    return None, seconds, error


# ----------------------------------------------------------------------------- parent
def soak_frames(args) -> int:
    from ti_sim.config import ConfigError
    value = getattr(args, "frames", None) or os.environ.get("STRESS_FRAMES") or SOAK_FRAMES
    try:
        value = int(value)
    except ValueError:
        raise ConfigError(f"STRESS_FRAMES={value!r} is not a whole number of frames.") from None
    if value < 2 * SOAK_SAMPLE_EVERY:
        raise ConfigError(f"the soak needs at least {2 * SOAK_SAMPLE_EVERY} frames, got {value}.")
    return value


def run(args) -> int:
    arch = getattr(args, "arch", "cpu")
    if arch not in ("cpu", "cuda", "vulkan", "gpu"):
        arch = "cpu"
    frames = soak_frames(args)
    os.makedirs(RESULTS, exist_ok=True)
    when = datetime.datetime.now(datetime.timezone.utc).astimezone().isoformat(timespec="seconds")
    started = time.perf_counter()
    rows, failures, sections = [], [], {}

    note("bench stress: stable dt of the bonded network (15 materials, bisection) ...")
    result, seconds, error = run_worker("stable_dt", arch)
    if result is None:
        failures.append(f"stable_dt: {error}")
    else:
        sections["stable_dt_s"] = seconds
        for r in result["rows"]:
            ms = spread(r["ms_per_substep"])
            rows.append({"section": "stable_dt", "knob": r["knob"], "value": r["value"], "case": r["case"],
                         "ms": ms["median"], "ms_spread": [ms["min"], ms["max"]], "ms_unit": "per substep",
                         "error": r["measured_over_limit"],
                         "error_measure": "largest stable dt measured / the solver's dt_limit = 2/omega_max "
                                          "(safe when >= 1, within 2x when <= 2)",
                         "passes": bool(r["safe"] and r["within_2x"]),
                         **{k: v for k, v in r.items() if k not in ("case", "knob", "value", "ms_per_substep")}})

    note("bench stress: stable dt of contacts (unbonded spheres) ...")
    result, seconds, error = run_worker("contact_dt", arch)
    if result is None:
        failures.append(f"contact_dt: {error}")
    else:
        sections["contact_dt_s"] = seconds
        for r in result["rows"]:
            ms = spread(r["ms_per_substep"])
            rows.append({"section": "contact_dt", "knob": "contact", "value": r["case"], "case": r["case"],
                         "ms": ms["median"], "ms_spread": [ms["min"], ms["max"]], "ms_unit": "per substep",
                         "error": r["measured_over_limit"],
                         "error_measure": f"largest dt keeping E = kinetic + elastic + gravity within "
                                          f"{ENERGY_MARGIN:.0%} of its start / the solver's dt_limit",
                         "passes": bool(r["safe"] and r["within_2x"]),
                         **{k: v for k, v in r.items() if k not in ("case", "ms_per_substep")}})

    violent_started = time.perf_counter()
    for name in VIOLENT:
        note(f"bench stress: violent input: {name} ...")
        result, seconds, error = run_worker(name, arch)
        if result is None:
            failures.append(f"{name}: {error}")
            rows.append({"section": "violent", "knob": "violent input", "value": name, "case": name,
                         "ms": None, "error": None, "error_measure": "max E(t) / E(0) - 1",
                         "outcome": f"worker failed: {error}", "passes": False})
            continue
        result["process_s"] = seconds
        rows.append({"section": "violent", "knob": "violent input", "value": name, "case": name,
                     "ms": result["ms_per_frame"], "ms_unit": "per frame",
                     "error": result["max_energy_ratio"] - 1.0,
                     "error_measure": "max over frames of E(t) / E(0) - 1, E = kinetic + elastic + gravity "
                                      "potential above the ground of elements and balls; E(0) = input kinetic "
                                      f"+ initial elastic + potential (bounded when <= {ENERGY_MARGIN})",
                     **{k: v for k, v in result.items() if k not in ("ms_per_frame",)}})
        note(f"bench stress:   {rows[-1]['outcome']}, max E/E0 {result['max_energy_ratio']:.4g}, "
             f"{result['frames_run']} frames, {seconds:.0f} s" + (f"; {result['message']}" if result["message"] else ""))
    note("bench stress: zero-thickness meshes through the CLI ...")
    result, seconds, error = run_worker("zero_thickness", arch)
    if result is None:
        failures.append(f"zero_thickness: {error}")
    else:
        for mesh, r in result["cli"].items():
            one_line = len(r["stderr"]) == 1 and r["stderr"][0].startswith("error: ")
            traceback = any("Traceback" in line for line in r["stderr"])
            rows.append({"section": "violent", "knob": "zero-thickness mesh (CLI)", "value": mesh,
                         "case": f"zero-thickness mesh: {mesh}", "ms": 1e3 * r["seconds"], "ms_unit": "per CLI run",
                         "error": 0.0 if (r["returncode"] == 2 and one_line and not traceback) else 1.0,
                         "error_measure": "0 when main.py exits with status 2 and one 'error: ...' sentence "
                                          "(no traceback), else 1",
                         "outcome": "stopped" if r["returncode"] == 2 else f"exit {r['returncode']}",
                         "passes": r["returncode"] == 2 and one_line and not traceback,
                         "returncode": r["returncode"], "message": " | ".join(r["stderr"])[:400]})
        for mesh, r in result["build_packing"].items():
            rows.append({"section": "violent", "knob": "zero-thickness mesh (build_packing)", "value": mesh,
                         "case": f"build_packing: {mesh}", "ms": None, "error": 0.0 if r["error"] else 1.0,
                         "error_measure": "0 when build_packing raises ConfigError, else 1",
                         "outcome": "stopped" if r["error"] else "accepted", "passes": bool(r["error"]),
                         "message": r["error"]})
    sections["violent_s"] = time.perf_counter() - violent_started

    note(f"bench stress: soak, {frames} frames of `wall` at {SOAK_SUBSTEPS} substeps per frame "
         f"(after a {SOAK_RESET_EVERY}-frame warm-up) ...")
    soak_result, seconds, error = run_worker("soak", arch, frames=frames)
    soak_doc = None
    if soak_result is None:
        failures.append(f"soak: {error}")
    else:
        s = soak_result["summary"]
        s["process_s"] = seconds
        soak_doc = soak_result
        rows.append({"section": "soak", "knob": "soak frames", "value": s["frames_done"], "case": "soak",
                     "ms": s["ms_per_frame"], "ms_spread": s["ms_spread"], "ms_unit": "per frame",
                     "error": s["rss_growth_mb"],
                     "error_measure": "resident memory (VmRSS) at the end minus after the warm-up cycle, MB",
                     "outcome": "no NaN" if s["error"] is None and s["state_finite"] else f"failed: {s['error']}",
                     "passes": (s["error"] is None and s["state_finite"] and s["frames_done"] == frames
                                and s["max_energy_over_budget"] <= 1.0 + ENERGY_MARGIN
                                and s["rss_growth_mb"] < SOAK_RSS_LIMIT_MB),
                     "passes_when": f"no error, finite, every sample's energy <= {1 + ENERGY_MARGIN:g} x (the "
                                    f"wall at rest + the balls thrown since the reset), RSS growth < "
                                    f"{SOAK_RSS_LIMIT_MB:g} MB",
                     **{k: v for k, v in s.items() if k not in ("ms_per_frame", "ms_spread")}})

    doc = {"suite": "stress", "machine": machine_name(), "arch": arch, "when": when,
           "revision": _revision(), "rows": rows, "failures": failures,
           "soak_samples": soak_doc["samples"] if soak_doc else None,
           "seconds": {**sections, "total": time.perf_counter() - started},
           "method": {"energy_margin": ENERGY_MARGIN, "stable_growth": STABLE_GROWTH,
                      "trial_substeps": TRIAL_SUBSTEPS, "bisect_range_x_dt_limit": BISECT_RANGE,
                      "bisect_iterations": BISECT_ITERATIONS, "confirm_substeps": CONFIRM_SUBSTEPS,
                      "stable_box_m": STABLE_BOX, "stable_spacing_m": STABLE_SPACING,
                      "soak": {"frames": frames, "substeps_per_frame": SOAK_SUBSTEPS,
                               "throw_every": SOAK_THROW_EVERY, "reset_every": SOAK_RESET_EVERY,
                               "sample_every": SOAK_SAMPLE_EVERY},
                      "note": __doc__.split("\n\n")[1]}}
    path = os.path.join(RESULTS, "stress.json")
    with open(path, "w") as f:
        json.dump(doc, f, indent=1, default=float)
    print_tables(doc)
    plot(doc, os.path.join(RESULTS, "stress.png"))
    note(f"bench stress: wrote {path} and stress.png in {time.perf_counter() - started:.0f} s")
    return 0 if not failures else 1


def _revision():
    from bench.sim import source_revision
    return source_revision()


def _fmt(x, spec=".3g"):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, spec)


def print_tables(doc) -> None:
    rows = doc["rows"]
    print(f"stress benchmark on {doc['machine']} ({doc['arch']}), {doc['when']}, revision {doc['revision']}")
    stable = [r for r in rows if r["section"] == "stable_dt"]
    if stable:
        r0 = stable[0]
        print(f"\nStable dt of the bonded network: {r0['elements']} elements, {r0['bonds']} bonds (jittered box "
              f"{STABLE_BOX[0]} x {STABLE_BOX[1]} x {STABLE_BOX[2]} m at {STABLE_SPACING} m), bonds unbreakable, "
              f"gravity and ground off; stable = E within {STABLE_GROWTH:g}x of E(0) over {TRIAL_SUBSTEPS} substeps")
        header = (f"{'case':<22} {'E/rho m2/s2':>11} {'zeta':>5} {'k_s/k_n':>7} {'dt_limit s':>10} "
                  f"{'measured s':>10} {'meas/limit':>10} {'meas/dt_max':>11} {'safe':>5} {'<=2x':>5} "
                  f"{'confirm':>7} {'ms/substep [min, max]':>22}")
        print(header)
        print("-" * len(header))
        for r in stable:
            lo, hi = r["ms_spread"]
            timing = f"{r['ms']:.3f} [{lo:.3f}, {hi:.3f}]"
            print(f"{r['case']:<22} {r['youngs_modulus'] / r['density']:>11.4g} {r['bond_damping_ratio']:>5.2g} "
                  f"{r['shear_ratio']:>7.3g} {r['dt_limit']:>10.4g} {r['dt_measured']:>10.4g} "
                  f"{r['measured_over_limit']:>10.3f} {r['measured_over_dt_max']:>11.3f} "
                  f"{'yes' if r['safe'] else 'NO':>5} {'yes' if r['within_2x'] else 'NO':>5} "
                  f"{str(r['confirmed_4x_longer_at_0.99']):>7} {timing:>22}")
        print("meas/limit: bracket width 0.1 %; confirm: stable for 4x the substeps at 0.99 of the measured dt.")
    contact = [r for r in rows if r["section"] == "contact_dt"]
    if contact:
        print(f"\nStable dt of contacts (unbonded r = 5 cm spheres of the wall's material dropped on the ground; "
              f"stable = E within {ENERGY_MARGIN:.0%} of E(0))")
        header = (f"{'case':<30} {'zeta_c':>6} {'dt_limit s':>10} {'meas/limit':>10} {'[lo, hi]':>16} "
                  f"{'meas/dt_max':>11} {'E ratio at dt_max':>17} {'ms/substep':>10}")
        print(header)
        print("-" * len(header))
        for r in contact:
            lo, hi = r["measured_over_limit_bracket"]
            print(f"{r['case']:<30} {r['contact_damping_ratio']:>6.3f} {r['dt_limit']:>10.4g} "
                  f"{r['measured_over_limit']:>10.3f} {f'[{lo:.3f}, {hi:.3f}]':>16} {r['measured_over_dt_max']:>11.3f} "
                  f"{r['energy_ratio_at_dt_max']:>17.4g} {r['ms']:>10.3f}")
    violent = [r for r in rows if r["section"] == "violent"]
    if violent:
        print(f"\nViolent inputs (bounded: E(t) <= {1 + ENERGY_MARGIN:g} E(0) and finite; or stopped with a "
              f"clear error)")
        header = (f"{'case':<40} {'outcome':<20} {'pass':>4} {'frames':>6} {'substeps':>8} "
                  f"{'ms/frame [min, max]':>24} {'max E/E0':>10} {'notes'}")
        print(header)
        print("-" * len(header))
        for r in violent:
            spread_ms = r.get("ms_spread")
            ms = (f"{_fmt(r['ms'], '.0f')} [{_fmt(spread_ms[0], '.0f')}, {_fmt(spread_ms[1], '.0f')}]"
                  if spread_ms else _fmt(r.get("ms"), ".0f"))
            ratio = _fmt(r["error"] + 1.0, ".4g") if r.get("error") is not None and r["knob"] == "violent input" else "-"
            print(f"{r['case'][:40]:<40} {r.get('outcome', '-')[:20]:<20} {'yes' if r.get('passes') else 'NO':>4} "
                  f"{r.get('frames_run', '-'):>6} {str(r.get('substeps_per_frame') or '-'):>8} {ms:>24} {ratio:>10} "
                  f"{violent_notes(r)}")
        print("ms/frame: median over the frames, [min, max]; the max is the first frame (kernels compiled or "
              "loaded from the offline cache). A zero-thickness row's ms is the whole CLI run.")
    soak_rows = [r for r in rows if r["section"] == "soak"]
    for r in soak_rows:
        print(f"\nSoak: {r['frames_done']} frames of {r['scene']} ({r['elements']} elements, {r['bonds']} bonds, "
              f"dust {'on' if r['dust'] else 'off'}) at {r['substeps_per_frame_cap']} substeps per frame "
              f"(a full 1/30 s frame is {r['substeps_per_full_frame']}: slow motion, {r['simulated_s']:.2f} s "
              f"simulated), after a {r['warmup_frames']}-frame warm-up; a ball every {r['throw_every']} frames "
              f"({r['throws']} throws), reset every {r['reset_every']} ({r['resets']} resets)")
        print(f"  took {r['wall_s']:.0f} s ({r['ms']:.1f} ms per frame median, [{r['ms_spread'][0]:.1f}, "
              f"{r['ms_spread'][1]:.1f}]); RSS {r['rss_start_mb']:.1f} MB after warm-up -> {r['rss_end_mb']:.1f} MB "
              f"at the end (growth {r['rss_growth_mb']:+.2f} MB, max {r['rss_max_mb']:.1f} MB, fitted slope "
              f"{r['rss_slope_mb_per_1000_frames']:+.3f} MB per 1000 frames); {r['outcome']}; energy at most "
              f"{r['max_energy_over_budget']:.3f} x the budget (wall at rest + balls thrown since the reset); "
              f"passes {r['passes']}; state finite "
              f"{r['state_finite']}, dust finite {r['dust_finite']}; most bonds broken in a cycle "
              f"{r['max_bonds_broken']}, most debris {r['max_debris_alive']}")
    for failure in doc["failures"]:
        print(f"failed: {failure}")


def violent_notes(r) -> str:
    notes = []
    if "hit" in r:
        notes.append(f"ball {r['ball_speed_in']:.0f}->{r['ball_speed_out']:.0f} m/s, hit {r['hit']}, "
                     f"through {r['passed_through']}, tunnelled silently {r['tunnelled_silently']}, "
                     f"max element speed {r['element_speed_max']:.3g} m/s")
    if "debris_capacity" in r:
        notes.append(f"debris {r['debris_alive']}/{r['debris_capacity']}, overflow {r['debris_overflow']}, "
                     f"mass balance error {r['mass_balance_error']:.2e}")
    for name in ("cell_capacity", "neighbor_capacity"):
        if name in r:
            notes.append(f"{name} {r[name]}: grid_overflow {r['grid_overflow']}, bonds broken {r['bonds_broken']}")
    if "log_count" in r:
        notes.append(f"log {r['log_entries']} entries of {r['log_count']} breaks (broken {r['bonds_broken']})")
    if "victim" in r:
        notes.append(f"NaN into element {r['victim']} before frame {r['injected_at_frame']}: stopped in frame "
                     f"{r['detected_at_frame']}, names it {r['names_victim']}, "
                     f"{r['elements_nonfinite_when_stopped']} elements non-finite then")
    if "dt_factor" in r:
        notes.append(f"dt {r['dt_factor']:g} x dt_limit: stopped in frame {r['detected_at_frame']}; frames "
                     f"ending above 2x E(0): {r['frames_energy_above_2x_before_stop']}; bonds broken "
                     f"{r['bonds_broken']}; max element speed {r['element_speed_max']:.3g} m/s")
    if "bond_damping_ratio" in r and "dt_factor" not in r:
        notes.append(f"zeta {r['bond_damping_ratio']:g} at dt = {r['dt'] / r['dt_limit']:.2f} dt_limit: "
                     f"{r['bonds_broken']} bonds broken with no load")
    if "element_speed_max_end" in r and "hit" not in r:
        notes.append(f"max element speed at the end {r['element_speed_max_end']:.3g} m/s")
    if r.get("message") and "victim" not in r:
        notes.append(f"'{r['message'][:110]}'")
    elif r.get("message"):
        notes.append(f"'{r['message'][:80]}'")
    return "; ".join(notes)


def plot(doc, path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    rows = doc["rows"]
    fig, axes = plt.subplots(2, 2, figsize=(14, 9))
    ax = axes[0][0]
    stable = [r for r in rows if r["section"] == "stable_dt"]
    contact = [r for r in rows if r["section"] == "contact_dt"]
    both = stable + contact
    if both:
        y = np.arange(len(both))
        ax.barh(y, [r["measured_over_limit"] for r in both], color=["tab:blue"] * len(stable) + ["tab:orange"] * len(contact),
                label="measured largest stable dt / dt_limit")
        ax.axvline(1.0, color="tab:red", lw=1, label="solver's dt_limit")
        ax.axvline(2.0, color="tab:red", lw=1, ls="--", label="2x dt_limit")
        dt_safety = stable[0]["dt_safety"] if stable else 0.8
        ax.axvline(dt_safety, color="tab:green", lw=1, ls=":", label=f"dt_max ({dt_safety:g} dt_limit)")
        ax.set_yticks(y)
        ax.set_yticklabels([r["case"] for r in both], fontsize=7)
        ax.invert_yaxis()
        ax.set_xscale("log")
        ax.set_xlim(0.08, 16.0)  # room on the right for the legend
        ax.set_xlabel("dt / dt_limit")
        ax.set_title("stable dt: measured vs the solver's bound (blue: bonded box, orange: contacts)", fontsize=9)
        ax.legend(fontsize=6.5, loc="lower right")
        ax.grid(True, axis="x", which="both", alpha=0.3)
    ax = axes[0][1]
    violent = [r for r in rows if r["section"] == "violent" and r["knob"] == "violent input" and r.get("error") is not None]
    if violent:
        y = np.arange(len(violent))
        ratios = [max(r["error"] + 1.0, 1e-3) for r in violent]
        colours = {"bounded": "tab:green", "stopped": "tab:blue", "energy grew": "tab:red"}
        ax.barh(y, ratios, color=[colours.get(r["outcome"], "k") for r in violent])
        ax.axvline(1.0 + ENERGY_MARGIN, color="tab:red", lw=1, ls="--", label=f"{1 + ENERGY_MARGIN:g} E(0)")
        ax.set_yticks(y)
        ax.set_yticklabels([f"{r['case']} ({r['outcome']})" for r in violent], fontsize=7)
        ax.invert_yaxis()
        ax.set_xscale("log")
        ax.set_xlabel("max E(t) / E(0) over the run (up to the stop)")
        ax.set_title("violent inputs: green bounded, blue stopped with an error, red energy grew", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(True, axis="x", which="both", alpha=0.3)
    samples = doc.get("soak_samples")
    soak_row = next((r for r in rows if r["section"] == "soak"), None)
    ax, ax2 = axes[1][0], axes[1][1]
    if samples and samples["frame"]:
        ax.plot(samples["frame"], samples["rss_mb"], color="tab:purple")
        ax.set_xlabel("soak frame")
        ax.set_ylabel("resident memory (VmRSS), MB")
        ax.set_title(f"soak: {soak_row['frames_done']} frames of {soak_row['scene']}, {soak_row['substeps_per_frame_cap']} "
                     f"substeps/frame, growth {soak_row['rss_growth_mb']:+.2f} MB", fontsize=9)
        ax.grid(True, alpha=0.3)
        ratio = np.asarray(samples["energy"]) / np.asarray(samples["energy_budget"])
        ax2.plot(samples["frame"], ratio, color="tab:gray", lw=0.8, label="E / budget")
        ax2.axhline(1.0 + ENERGY_MARGIN, color="tab:red", lw=1, ls="--")
        ax2.set_xlabel("soak frame")
        ax2.set_ylabel("E / (wall at rest + balls thrown since the reset)")
        twin = ax2.twinx()
        twin.plot(samples["frame"], samples["bonds_broken"], color="tab:blue", alpha=0.45, lw=0.8, label="bonds broken")
        twin.set_ylabel("bonds broken in the current cycle")
        ax2.set_title(f"soak: E / budget (grey; red: {1 + ENERGY_MARGIN:g}), bonds broken (blue, right); "
                      f"reset every {soak_row['reset_every']} frames", fontsize=9)
        ax2.grid(True, alpha=0.3)
    fig.suptitle(f"bench stress: {doc['machine']} ({doc['arch']}), {doc['when']}", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


if __name__ == "__main__":
    sys.exit(worker_main(sys.argv[1:]))
