"""`python main.py bench accuracy`: run time against error, relative to a reference run, for
each knob that trades speed for accuracy, side by side. Results: bench/results/accuracy.json
(the format of bench/report.py: rows with knob, value, ms, error, error_measure; `default:
true` on the configured default, `why_default` on that row) and accuracy.png (one log-log
panel per knob, ms on x, error on y, the default starred and labelled). The measures and
knobs are bench/accuracy_cases.py's, the table, plot and sentences bench/accuracy_report.py's.

Simulation (the `wall` scene, one compiled World for every setting; every run starts from the
scene's settled state with the scene's ball moved along its ballistic path to BALL_GAP before
it touches the wall, so t = 0 is the impact; frames of 1/30 s run as the window and the renderer run them,
Simulation.step_frame: the elements, then the dust grid once it holds dust):
* knob `dt_safety` (SolverConfig.dt_safety, substep = dt_safety * World.dt_limit) against a
  reference with no shortcut: the default substep / REFERENCE_DIVISOR and sleeping off; one
  row runs at the other stable step bound (solver.step_bound "spectral" beside the default
  "gershgorin", given as its fraction of the default's: `bound` says which), the update's
  exact linear limit, so no row runs above it;
* knob `sleep_speed` (SolverConfig.sleep_speed: an element slower than this for sleep_time is
  not integrated until something wakes it; 0 turns sleeping off) at the default substep;
* knob `stiffness_scale`: Young's modulus times s (bond and contact stiffness, bond damping
  times sqrt(s), the substep from the softer limit, the state settled again), against the same
  full-stiffness reference. A softer wall is another model: its error does not vanish with dt.
Errors in two regimes. Deterministic (ELASTIC_FRAMES frames of the impact with every bond
unbreakable and crushing off): element position RMS in m at the frame ends, the largest one.
After fracture (FRACTURE_FRAMES frames, bonds and crushing as configured), where single runs
are chaotic so only aggregates are compared: the broken-bond count over the frame ends (L1 of
the difference over L1 of the reference), the element-weighted fragment size distribution
(Wasserstein-1 distance of log10 size, in decades; a Kolmogorov-Smirnov distance would jump
with every element the anchored wall, which holds most of them, loses), the debris mass and
the dust mass made (relative), the ball's centre and the live elements' centre of mass (m).
The chaos floor is what a 0.1 mm nudge of the ball does (mean over NUDGES), at the default
substep or to the reference, whichever is larger: the reference is one chaotic run too, so its
own spread is part of any distance to it. Errors at that level are noise, not the knob. The
paired errors are the default's distance to the reference with the same ball, averaged over
the unnudged pair and each nudge's: an estimate of the default's error less at the mercy of
one chaotic draw than the single pair in the table.
ms = wall time of the whole simulation frame (sim + dust), median and [min, max] over the
frames of the fracture run, after a warm-up run that compiles everything.

Dust (bench/dust.py's box, its 1 kg/frame source spread over a ball of SOURCE_RADIUS, fed for
DUST_SOURCE_FRAMES of DUST_FRAMES frames of 1/30 s): knob `dust_resolution` against
DUST_REFERENCE (run twice: the rerun's distance is the floor), knob `pressure_iterations` at
the default resolution against ITERATION_REFERENCE iterations.
Errors, each over the reference's mass: the L1 distance of the mass per block of the coarsest
grid's cell (cells split exactly by overlap: where the dust went, at a scale every grid
resolves) and of the density trilinearly resampled onto the reference's cells (the detail a
coarse grid cannot hold, a point source's cell included); and the divergence residual
max|div| after / before projection (median over the frames). ms = median DustGrid.step.

Contacts (accuracy_cases.bounce: an isolated sphere on the ground and two spheres, 5 cm, no
gravity, each started at CONTACT_PHASES gaps so the contact begins at different fractions of a substep): knob
`contact_dt`, the substep as a multiple of the solver's own (1 = what the app runs), for each
law; error = the largest |e_measured / e - 1| over CONTACT_RESTITUTIONS and the phases. ms =
wall time of one contact's substeps.

Rendering (bench/volume.py's measure on its `wall` workload at 640x360 only): knobs
`hull_samples` (the default step of VolumeConfig.target_step cells is the count marked) and
`slices`, image RMSE against a hull march with 16x the largest sample count.
"""
import dataclasses
import statistics
import time

import numpy as np
import taichi as ti

from bench import dust as dust_bench
from bench import REFERENCE_DIVISOR, ensure_taichi, machine_name, note
from bench import volume as volume_bench
from bench.accuracy_cases import (BALL_GAP, FRACTURE_MEASURES, FRAME_DT, ball_at_contact, bounce, bounce_world,
                                  density_l1,
                                  elastic_errors, fracture_errors, mass_l1, observed, position_rms,
                                  relative_error, run_frames, sleep_speed, stiffness_scaled, unbreakable)
from bench.accuracy_report import plot, print_table, why_defaults
from bench.report import RESULTS, now, write_results
from scenes import get_scene
from ti_sim.build import build_simulation, settle_in_place
from ti_sim.config import CONTACT_LAWS, DustConfig, MaterialConfig
from ti_sim.dust import DustGrid

SCENE = "wall"
DT_SAFETY = (1.0, 0.5, 0.25)
STIFFNESS_SCALES = (1.0, 0.5, 0.25, 0.1)
SLEEP_SPEEDS = (0.0, 1e-2)
"""m/s, beside the scene's own: off, and ten times the default's (SolverConfig.sleep_speed)."""
ELASTIC_FRAMES = 2
FRACTURE_FRAMES = 15
NUDGES = ((1e-4, 0.0, 0.0), (0.0, 1e-4, 0.0), (0.0, 0.0, 1e-4))
"""Ball position offsets, m, of the chaos-floor runs: 0.1 mm, 1e-3 of the element spacing,
about what the substep changes in the impact already (a 1 um nudge had not yet spread to the
ball's path in FRACTURE_FRAMES frames)."""
DUST_RESOLUTIONS = (16, 32, 48)
DUST_REFERENCE = (64, 80)
"""(resolution, pressure iterations) of the dust resolution sweep's reference."""
DUST_ITERATIONS = (10, 20, 40, 80, 160)
ITERATION_REFERENCE = 640
DUST_FRAMES = 30
DUST_SOURCE_FRAMES = 10
SOURCE_RADIUS = 0.3
"""m: the dust source is spread over a ball this large (at least the coarsest cell) instead of
bench/dust.py's one-cell deposit: a fixed mass put into one cell has a concentration, and so
a buoyant kick, that grows as 1 / h^3, so that workload changes its physics with the grid
(and at 64^3 two runs of it differ by a mass L1 of 0.3)."""
SOURCE_POINTS = 8
"""Deposit points per axis of the lattice over the source ball."""
RENDER_RES = (640, 360)
CONTACT_DT = (0.25, 0.5, 1.0, 1.5, 2.0)
CONTACT_RESTITUTIONS = (0.1, 0.3, 0.6, 0.9, 1.0)
CONTACT_PHASES = (0.0003, 0.0011, 0.0019)
"""Starting gaps, m."""


def _spread(values):
    return statistics.median(values), [min(values), max(values)]


# ----------------------------------------------------------------------------- simulation sweeps
def simulation_rows(scene):
    built = build_simulation(scene)
    world, packing = built.world, built.packing
    anchored = scene.anchored(packing.positions)
    default_dt = world.dt_max
    # the configured fraction (an explicit SolverConfig.dt is shown as its fraction of the limit)
    default_safety = scene.solver.dt_safety if scene.solver.dt is None else default_dt / world.dt_limit
    ball = ball_at_contact(world, scene.projectiles[0])
    note(f"accuracy: {scene.name}: {world.n_elements} elements, {world.n_bonds} bonds, default "
         f"dt {default_dt:.3g} s (dt_safety {default_safety:g}), ball {BALL_GAP * 1e3:g} mm from the wall")

    def fracture(label, thrown=ball, dt_max=None):
        run = run_frames(built, FRACTURE_FRAMES, thrown, outcome=True, dt_max=dt_max)
        note(f"  {label}: fracture {run['substeps_per_frame']} substeps/frame, "
             f"{statistics.median(run['ms']):.0f} ms/frame, {run['broken'][-1]} bonds broken")
        return run

    def elastic(dt_max=None):
        with unbreakable(world):
            return run_frames(built, ELASTIC_FRAMES, ball, positions=True, dt_max=dt_max)

    note("accuracy: warm-up (compiles the world and the dust grid) ...")
    run_frames(built, 2, ball)
    reference_dt = default_dt / REFERENCE_DIVISOR
    note(f"accuracy: reference at dt / {REFERENCE_DIVISOR} = {reference_dt:.3g} s ...")
    with sleep_speed(world, 0.0):
        ref_elastic, ref_fracture = elastic(reference_dt), fracture("reference", dt_max=reference_dt)
    runs = {}
    other = "spectral" if world.solver.step_bound == "gershgorin" else "gershgorin"
    other_safety = world.model.step_limit_with(other) / world.dt_limit
    for safety in sorted(set(DT_SAFETY) | {default_safety, other_safety}, reverse=True):
        dt = safety * world.dt_limit
        runs[("dt_safety", safety)] = (elastic(dt), fracture(f"dt_safety {safety:g}", dt_max=dt))
    default_fracture = runs[("dt_safety", default_safety)][1]
    floors, reference_floors = [], []
    paired = [fracture_errors(default_fracture, ref_fracture)]  # the default against the reference, same ball
    for nudge in NUDGES:
        nudged = dataclasses.replace(ball, position=tuple(np.add(ball.position, nudge)))
        run = fracture(f"chaos floor, ball nudged {nudge} m", nudged)
        with sleep_speed(world, 0.0):
            ref_run = fracture(f"chaos floor, reference, ball nudged {nudge} m", nudged, dt_max=reference_dt)
        floors.append(fracture_errors(run, default_fracture))
        reference_floors.append(fracture_errors(ref_run, ref_fracture))
        paired.append(fracture_errors(run, ref_run))
    default_sleep = scene.solver.sleep_speed
    runs[("sleep_speed", default_sleep)] = runs[("dt_safety", default_safety)]
    for speed in SLEEP_SPEEDS:
        if speed != default_sleep:
            with sleep_speed(world, speed):
                runs[("sleep_speed", speed)] = (elastic(), fracture(f"sleep_speed {speed:g}"))
    runs[("stiffness_scale", 1.0)] = runs[("dt_safety", default_safety)]
    for scale in STIFFNESS_SCALES:
        if scale == 1.0:
            continue
        with stiffness_scaled(world, scale, lambda: settle_in_place(world, packing, anchored, scene.settle_time)):
            runs[("stiffness_scale", scale)] = (elastic(), fracture(f"stiffness x {scale:g}"))

    rows = []
    spacing = scene.spacing
    for (knob, value), (el, fr) in runs.items():
        default = value == {"dt_safety": default_safety, "sleep_speed": default_sleep}.get(knob, 1.0)
        ms, spread = _spread(fr["ms"])
        errs = elastic_errors(el, ref_elastic, spacing)
        bound = other if knob == "dt_safety" and value == other_safety else world.solver.step_bound
        rows.append({"knob": knob, "value": value, "default": default, "reference": False, "bound": bound,
                     "dt": fr["dt"], "substeps_per_frame": fr["substeps_per_frame"],
                     "ms": ms, "ms_spread": spread, "ms_sim": statistics.median(fr["ms_sim"]),
                     "frames_timed": len(fr["ms"]), "error": errs["position_rms_m"],
                     "error_measure": f"element position RMS against the reference, m, largest over "
                                      f"{ELASTIC_FRAMES} frame ends of the impact with unbreakable bonds",
                     **{k: v for k, v in errs.items() if k != "position_rms_m"},
                     "errors": fracture_errors(fr, ref_fracture), "observed": observed(fr)})
    ms, spread = _spread(ref_fracture["ms"])
    rows.append({"knob": "dt_safety", "value": default_safety / REFERENCE_DIVISOR, "default": False,
                 "reference": True, "dt": ref_fracture["dt"],
                 "substeps_per_frame": ref_fracture["substeps_per_frame"], "ms": ms, "ms_spread": spread,
                 "ms_sim": statistics.median(ref_fracture["ms_sim"]), "frames_timed": len(ref_fracture["ms"]),
                 "error": 0.0, "error_measure": "the reference itself", "observed": observed(ref_fracture)})
    floor = {k: max(statistics.mean(f[k] for f in floors), statistics.mean(f[k] for f in reference_floors))
             for k in FRACTURE_MEASURES}
    info = {"scene": scene.name, "elements": world.n_elements, "bonds": world.n_bonds,
            "spacing_m": spacing, "dt_limit_s": world.dt_limit, "default_dt_s": default_dt,
            "default_dt_safety": default_safety, "default_sleep_speed": default_sleep,
            "youngs_modulus_pa": scene.material.youngs_modulus,
            "reference_dt_s": reference_dt, "ball": dataclasses.asdict(ball),
            "elastic_frames": ELASTIC_FRAMES, "fracture_frames": FRACTURE_FRAMES,
            "fracture_measures": FRACTURE_MEASURES, "chaos_floor": floor, "chaos_floor_runs": floors,
            "chaos_floor_reference_runs": reference_floors,
            "paired_errors": {k: statistics.mean(p[k] for p in paired) for k in FRACTURE_MEASURES},
            "paired_error_runs": paired,
            "reference_broken_bonds": ref_fracture["broken"],
            "reference_elastic_motion_m": [position_rms(x, ref_elastic["start"])
                                           for x in ref_elastic["positions"]]}
    return rows, info


# ----------------------------------------------------------------------------- dust sweeps
def source_kernel(centre=(0.0, 0.5, 0.0), velocity=(2.0, 1.0, 0.0), radius=SOURCE_RADIUS,
                  points=SOURCE_POINTS):
    """bench/dust.py's source (1 kg a call at 0.5 m, moving at (2, 1, 0) m/s) spread evenly
    over the lattice points of a ball of `radius` (SOURCE_RADIUS says why)."""
    offsets = (np.stack(np.meshgrid(*[np.arange(points)] * 3, indexing="ij"), -1) + 0.5) / points * 2 - 1
    count = int((np.linalg.norm(offsets, axis=-1) <= 1.0).sum())

    @ti.kernel
    def puff(grid: ti.template(), mass: ti.f32):
        for a, b, c in ti.ndrange(points, points, points):
            o = (ti.Vector([a, b, c]) + 0.5) / points * 2.0 - 1.0
            if o.norm() <= 1.0:
                grid.deposit(ti.Vector(centre) + radius * o, mass / count, ti.Vector(velocity))
    return puff


def centroid(density, lower, h) -> np.ndarray:
    rho = np.asarray(density, np.float64)
    axes = [lower[a] + (np.arange(rho.shape[a]) + 0.5) * h for a in range(3)]
    return np.array([(rho.sum(axis=tuple(b for b in range(3) if b != a)) * axes[a]).sum()
                     for a in range(3)]) / rho.sum()


def dust_run(grid, puff, frames: int = DUST_FRAMES, source_frames: int = DUST_SOURCE_FRAMES) -> dict:
    """The source for `source_frames`, then drift: `frames` steps of FRAME_DT from clear air."""
    grid.clear()
    ms, residual = [], []
    for frame in range(frames):
        if frame < source_frames:
            puff(grid, 1.0)
        ti.sync()
        started = time.perf_counter()
        grid.step(FRAME_DT)  # reads last_residual: its one sync
        ms.append(1e3 * (time.perf_counter() - started))
        residual.append(grid.last_residual)
    return {"density": grid.density.to_numpy(), "lower": grid.lower, "h": grid.h, "ms": ms,
            "residual": residual, "mass": grid.total_mass(), "dims": grid.dims,
            "iterations": grid.config.pressure_iterations}


def dust_errors(run, ref, block) -> dict:
    fields = (run["density"], run["lower"], run["h"], ref["density"], ref["lower"], ref["h"])
    return {"mass_l1": mass_l1(*fields, block), "density_l1": density_l1(*fields),
            "centroid_m": float(np.linalg.norm(centroid(*fields[:3]) - centroid(*fields[3:]))),
            "mass_rel": relative_error(run["mass"], ref["mass"])}


def dust_rows():
    puff = source_kernel()
    base = DustConfig()
    # blocks of the coarsest grid's cell: a scale every grid of the sweep resolves
    block = float(np.max(np.subtract(dust_bench.UPPER, dust_bench.LOWER))) / min(DUST_RESOLUTIONS)
    grids = {}

    def grid_for(resolution):
        if resolution not in grids:
            grid = DustGrid(dataclasses.replace(base, resolution=resolution), dust_bench.LOWER, dust_bench.UPPER)
            puff(grid, 1.0)
            grid.step(FRAME_DT)  # compile outside the timing
            ti.sync()
            grids[resolution] = grid
        return grids[resolution]

    def with_iterations(resolution, iterations):
        grid = grid_for(resolution)
        saved = grid.config
        grid.config = dataclasses.replace(saved, pressure_iterations=iterations)
        try:
            run = dust_run(grid, puff)
        finally:
            grid.config = saved
        note(f"  dust {resolution:3d} cells, {iterations:3d} iterations: "
             f"{statistics.median(run['ms']):7.1f} ms/frame, residual {statistics.median(run['residual']):.2e}")
        return run

    note(f"accuracy: dust reference {DUST_REFERENCE[0]} cells, {DUST_REFERENCE[1]} iterations (twice) ...")
    ref_res = with_iterations(*DUST_REFERENCE)
    rerun = dust_errors(with_iterations(*DUST_REFERENCE), ref_res, block)
    ref_it = with_iterations(base.resolution, ITERATION_REFERENCE)
    runs = {}
    for res in sorted(set(DUST_RESOLUTIONS) | {base.resolution}):
        runs[("dust_resolution", res)] = with_iterations(res, base.pressure_iterations)
    for n in sorted(set(DUST_ITERATIONS) | {base.pressure_iterations}):
        key = ("dust_resolution", base.resolution) if n == base.pressure_iterations else None
        runs[("pressure_iterations", n)] = runs[key] if key else with_iterations(base.resolution, n)

    def row(knob, value, run, ref, default, reference=False):
        ms, spread = _spread(run["ms"])
        errs = dust_errors(run, ref, block)
        residual = statistics.median(run["residual"])
        primary = ("mass_l1", errs["mass_l1"]) if knob == "dust_resolution" else ("residual", residual)
        return {"knob": knob, "value": value, "default": default, "reference": reference,
                "resolution": max(run["dims"]), "iterations": run["iterations"],
                "cells": int(np.prod(run["dims"])), "ms": ms, "ms_spread": spread,
                "frames_timed": len(run["ms"]), "error": 0.0 if reference else primary[1],
                "error_measure": DUST_MEASURES[primary[0]] if not reference else "the reference itself",
                **errs, "residual": residual, "residual_last": run["residual"][-1]}

    rows = []
    for (knob, value), run in runs.items():
        ref = ref_res if knob == "dust_resolution" else ref_it
        default = value == (base.resolution if knob == "dust_resolution" else base.pressure_iterations)
        rows.append(row(knob, value, run, ref, default))
    rows.append(row("dust_resolution", DUST_REFERENCE[0], ref_res, ref_res, False, True))
    rows.append(row("pressure_iterations", ITERATION_REFERENCE, ref_it, ref_it, False, True))
    info = {"workload": f"bench/dust.py's 4 m box and 1 kg/frame source moving (2, 1, 0) m/s, spread over "
                        f"a {SOURCE_RADIUS:g} m ball at 0.5 m",
            "frames": DUST_FRAMES, "source_frames": DUST_SOURCE_FRAMES, "frame_dt": FRAME_DT,
            "solver": base.pressure_solver, "resolution_reference": list(DUST_REFERENCE),
            "iteration_reference": ITERATION_REFERENCE, "block_m": block, "measures": DUST_MEASURES,
            "reference_rerun": rerun}
    return rows, info


DUST_MEASURES = {
    "mass_l1": "dust mass per block of the coarsest grid's cell: L1 against the reference / reference "
               f"mass, after {DUST_FRAMES} frames",
    "density_l1": "density L1 against the reference (resampled onto its cells) / reference mass, "
                  f"after {DUST_FRAMES} frames",
    "centroid_m": "distance of the dust's centre of mass from the reference's, m",
    "residual": "divergence residual max|div| after / before projection, median over the frames",
}


# ----------------------------------------------------------------------------- rendering sweeps
def render_rows():
    """bench/volume.py's measure on its wall workload at RENDER_RES only, the default hull
    sample count added to its counts (its module constants are swapped for the call)."""
    saved = volume_bench.RESOLUTIONS, volume_bench.HULL_SAMPLES
    measured = []
    try:
        volume_bench.RESOLUTIONS = (RENDER_RES,)
        note(f"accuracy: the wall's dust at frame {volume_bench.WALL_FRAME} (bench/volume.py) ...")
        workload = volume_bench.wall_workload()
        grid, config = workload[1], workload[6]
        default_hull = int(round(np.linalg.norm(grid.dims) / config.target_step))
        volume_bench.HULL_SAMPLES = tuple(sorted(set(saved[1]) | {default_hull}))
        volume_bench.measure(ti, workload, measured, {})
        reference = 16 * max(volume_bench.HULL_SAMPLES)
    finally:
        volume_bench.RESOLUTIONS, volume_bench.HULL_SAMPLES = saved
    rows = []
    for r in measured:
        knob = "hull_samples" if r["method"] == "hull" else "slices"
        default = r["samples"] == (default_hull if knob == "hull_samples" else config.slices)
        rows.append({"knob": knob, "value": r["samples"], "default": default, "reference": False,
                     "res": r["res"], "ms": r["ms"], "error": r["rmse"], "max_error": r["max_error"],
                     "error_measure": f"display-image RMSE against a hull march with {reference} "
                                      "samples per grid diagonal (wall dust, its look)",
                     "samples_taken": r["samples_taken"]})
    info = {"workload": f"bench/volume.py wall workload, frame {volume_bench.WALL_FRAME}, "
                        f"{RENDER_RES[0]}x{RENDER_RES[1]}", "grid": list(grid.dims),
            "default_hull_samples": default_hull, "target_step_cells": config.target_step,
            "default_slices": config.slices, "reference_samples": reference,
            "ms": f"median of {volume_bench.REPEATS} renders after one warm-up"}
    return rows, info


# ----------------------------------------------------------------------------- contacts
def contact_rows():
    """Restitution error of the contact law against the substep (see the module docstring)."""
    rows = []
    for law in CONTACT_LAWS:
        for kind in ("sphere-ground", "sphere-sphere"):
            world = bounce_world(kind, MaterialConfig(contact_law=law, friction=0.0))

            def timed_bounce(gap, dt):
                t0 = time.perf_counter()
                rebound = bounce(world, gap, 0.02, dt)
                return rebound, 1e3 * (time.perf_counter() - t0)
            timed_bounce(CONTACT_PHASES[0], world.dt_max)  # compiles
            for multiple in CONTACT_DT:
                worst, times = 0.0, []
                for e in CONTACT_RESTITUTIONS:
                    world.set_parameters(restitution=e, friction=0.0)
                    for gap in CONTACT_PHASES:
                        rebound, ms = timed_bounce(gap, multiple * world.dt_max)
                        worst = max(worst, abs(rebound / e - 1.0))
                        times.append(ms)
                rows.append({"knob": "contact_dt", "law": law, "pair": kind, "value": multiple,
                             "default": multiple == 1.0 and law == "linear", "reference": False,
                             "dt_s": multiple * world.dt_max, "ms": statistics.median(times), "error": worst,
                             "error_measure": "largest |e_measured / e - 1| over e in "
                                              f"{CONTACT_RESTITUTIONS} and {len(CONTACT_PHASES)} entry phases"})
                note(f"  contacts {law} {kind}: dt x {multiple:g}: restitution off by up to {100 * worst:.2f}%")
    return rows


def run(args=None):
    arch = ensure_taichi()
    started = time.perf_counter()
    scene = get_scene(SCENE)
    parts = {}

    def timed(name, measure, *a):
        t0 = time.perf_counter()
        result = measure(*a)
        parts[name] = time.perf_counter() - t0
        note(f"accuracy: {name} part took {parts[name]:.0f} s")
        return result

    sim_rows, sim = timed("simulation", simulation_rows, scene)
    dust_part, dust = timed("dust", dust_rows)
    render_part, render = timed("rendering", render_rows)
    contact_part = timed("contacts", contact_rows)
    rows = sim_rows + dust_part + render_part + contact_part
    why = why_defaults(rows, sim, dust, render)
    for r in rows:
        if r["default"]:
            r["why_default"] = why.get(r["knob"], "")
    out = {"suite": "accuracy", "machine": machine_name(), "arch": arch,
           "when": now(),
           "seconds": time.perf_counter() - started, "seconds_by_part": parts, "simulation": sim, "dust": dust, "render": render,
           "why_default": why, "rows": rows}
    write_results("accuracy", out, default=_jsonable)
    plot(rows, sim, dust, f"{RESULTS}/accuracy.png")
    print_table(rows, sim, dust, render)
    print("\ncontacts: restitution error (largest over e and entry phase) against the substep / the solver's own")
    for r in contact_part:
        print(f"  {r['law']:<7}{r['pair']:<15}dt x {r['value']:<5g}{100 * r['error']:7.2f}%  {r['ms']:7.1f} ms")
    print("\nwhy the defaults:")
    for knob, text in why.items():
        print(f"  {knob}: {text}")
    note(f"accuracy: {out['seconds']:.0f} s; bench/results/accuracy.json and accuracy.png written")
    return out


def _jsonable(value):
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, np.generic):
        return value.item()
    raise TypeError(f"{type(value).__name__} is not JSON serialisable")


if __name__ == "__main__":
    run()
