"""`python main.py bench accuracy`: run time against error, relative to a reference run, for
each knob that trades speed for accuracy, side by side. Results: bench/results/accuracy.json
(shared/CONTRACTS.md: rows with knob, value, ms, error, error_measure; `default: true` on the
configured default, `why_default` on that row) and accuracy.png (one log-log panel per knob,
ms on x, error on y, the default starred and labelled).

Simulation (the `wall` scene, one compiled World for every setting; every run starts from the
scene's settled state with the scene's ball moved along its ballistic path to BALL_GAP before
it touches the wall, so t = 0 is the impact; frames of 1/30 s run as Shot.step runs them:
World.advance, then the dust grid once it holds dust):
* knob `dt_safety` (SolverConfig.dt_safety, substep = dt_safety * World.dt_limit) against a
  reference at the default substep / REFERENCE_DIVISOR;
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
The chaos floor is what a 0.1 mm nudge of the ball does at the default substep (mean over
NUDGES): errors at that level are noise, not the knob.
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

Rendering (bench/volume.py's measure on its `wall` workload at 640x360 only): knobs
`hull_samples` (the default step of VolumeConfig.target_step cells is the count marked) and
`slices`, image RMSE against a hull march with 16x the largest sample count.
"""
import contextlib
import dataclasses
import datetime
import json
import os
import statistics
import sys
import time

import numpy as np

from bench import ensure_taichi, machine_name, note

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "bench", "results")
SCENE = "wall"
FRAME_DT = 1.0 / 30.0
DT_SAFETY = (1.3, 1.0, 0.5, 0.25)
REFERENCE_DIVISOR = 8
STIFFNESS_SCALES = (1.0, 0.5, 0.25, 0.1)
ELASTIC_FRAMES = 2
FRACTURE_FRAMES = 15
BALL_GAP = 0.005
"""m between the ball and the nearest element when a run starts."""
NUDGES = ((1e-4, 0.0, 0.0), (0.0, 1e-4, 0.0), (0.0, 0.0, 1e-4))
"""Ball position offsets, m, of the chaos-floor runs: 0.1 mm, 1e-3 of the element spacing,
about what the substep changes in the impact already (a 1 um nudge had not yet spread to the
ball's path in FRACTURE_FRAMES frames)."""
UNBREAKABLE = 1e6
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


# ----------------------------------------------------------------------------- measures
def position_rms(x, x_ref) -> float:
    """Root mean square over the elements of |x - x_ref|, m."""
    d = np.asarray(x, np.float64) - np.asarray(x_ref, np.float64)
    return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))


def curve_distance(curve, reference) -> float:
    """sum |curve - reference| / sum |reference| over matching samples (0 if both vanish)."""
    a, b = np.asarray(curve, np.float64), np.asarray(reference, np.float64)
    den = np.abs(b).sum()
    num = np.abs(a - b).sum()
    return float(num / den) if den > 0 else (0.0 if num == 0 else float("inf"))


def relative_error(value, reference) -> float:
    if reference == 0:
        return 0.0 if value == 0 else float("inf")
    return abs(float(value) - float(reference)) / abs(float(reference))


def size_distance(sizes, reference) -> float:
    """Wasserstein-1 distance between two distributions of log10 size (decades): how far,
    on average, the sizes must move to turn one into the other. Unlike a Kolmogorov-Smirnov
    distance it does not jump when the one fragment holding most elements (the anchored
    wall) changes its size by a few elements."""
    from scipy.stats import wasserstein_distance
    return float(wasserstein_distance(np.log10(sizes), np.log10(reference)))


def fragment_sizes(bonds, intact, alive) -> np.ndarray:
    """Element-weighted fragment sizes: for each live element, the element count of its
    fragment (connected components of the intact bonds, ti_sim.control.fragments)."""
    from ti_sim.control import fragments
    alive = np.asarray(alive, bool)
    labels = fragments(len(alive), np.asarray(bonds), np.asarray(intact, bool))
    counts = np.bincount(labels[alive], minlength=labels.max() + 1)
    return counts[labels[alive]]


def resampled(density, lower, h, points) -> np.ndarray:
    """Trilinear samples of a cell-centred field (cells of edge h from `lower`) at points
    (P, 3), clamped to the outermost cell centres."""
    from scipy.ndimage import map_coordinates
    coords = ((np.asarray(points, np.float64) - np.asarray(lower)) / h - 0.5).T
    return map_coordinates(np.asarray(density, np.float64), coords, order=1, mode="nearest")


def density_l1(density, lower, h, ref_density, ref_lower, ref_h) -> float:
    """L1 distance of a density field (kg/m^3) to a reference one over the reference's
    cells, after resampling onto its cell centres, relative to the reference's mass."""
    ref = np.asarray(ref_density, np.float64)
    axes = [ref_lower[a] + (np.arange(ref.shape[a]) + 0.5) * ref_h for a in range(3)]
    points = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    mine = resampled(density, lower, h, points).reshape(ref.shape)
    mass = ref.sum()
    return float(np.abs(mine - ref).sum() / mass) if mass > 0 else 0.0


def _overlaps(lower, h, cells, edges) -> np.ndarray:
    """(blocks, cells) fraction of each cell (from `lower`, edge h) inside each block."""
    lo = lower + h * np.arange(cells)
    width = np.minimum(edges[1:, None], lo[None, :] + h) - np.maximum(edges[:-1, None], lo[None, :])
    return np.clip(width, 0.0, None) / h


def block_mass(density, lower, h, block_lower, block, blocks) -> np.ndarray:
    """Mass (kg) of a cell-centred density in each cube of edge `block` of a blocks^3 grid
    from block_lower: exact for any cell size (cells split by their overlap)."""
    rho = np.asarray(density, np.float64)
    w = [_overlaps(lower[a], h, rho.shape[a], block_lower[a] + block * np.arange(blocks[a] + 1))
         for a in range(3)]
    return np.einsum("ai,bj,ck,ijk->abc", w[0], w[1], w[2], rho, optimize=True) * h ** 3


def mass_l1(density, lower, h, ref_density, ref_lower, ref_h, block) -> float:
    """L1 distance of the mass per block of edge `block` (over the reference's domain) to the
    reference's, relative to the reference's mass: where the dust went, at a scale every
    grid of the sweep resolves."""
    ref = np.asarray(ref_density)
    blocks = [int(round(ref.shape[a] * ref_h / block)) for a in range(3)]
    mine = block_mass(density, lower, h, ref_lower, block, blocks)
    theirs = block_mass(ref, ref_lower, ref_h, ref_lower, block, blocks)
    total = theirs.sum()
    return float(np.abs(mine - theirs).sum() / total) if total > 0 else 0.0


def elastic_errors(run, ref, spacing) -> dict:
    per_frame = [position_rms(x, xr) for x, xr in zip(run["positions"], ref["positions"])]
    signal = [position_rms(xr, ref["start"]) for xr in ref["positions"]]
    worst = max(per_frame)
    return {"position_rms_m": worst, "position_rms_per_frame_m": per_frame,
            "position_rms_over_spacing": worst / spacing,
            "position_rms_over_motion": worst / max(max(signal), 1e-30)}


FRACTURE_MEASURES = {
    "broken_bonds_l1": "broken-bond count at the frame ends: L1 of the difference / L1 of the reference",
    "fragment_w1_log10": "element-weighted fragment size distribution: Wasserstein-1 distance of "
                         "log10 size, decades",
    "debris_mass_rel": "debris mass at the end, relative",
    "dust_mass_rel": "dust mass made (injected into the grid) at the end, relative",
    "ball_m": "ball centre at the end, m",
    "centre_of_mass_m": "centre of mass of the live elements at the end, m",
}


def fracture_errors(run, ref) -> dict:
    return {
        "broken_bonds_l1": curve_distance(run["broken"], ref["broken"]),
        "fragment_w1_log10": size_distance(run["fragment_sizes"], ref["fragment_sizes"]),
        "debris_mass_rel": relative_error(run["debris_mass"], ref["debris_mass"]),
        "dust_mass_rel": relative_error(run["dust_mass"], ref["dust_mass"]),
        "ball_m": float(np.linalg.norm(run["ball"] - ref["ball"])),
        "centre_of_mass_m": float(np.linalg.norm(run["centre_of_mass"] - ref["centre_of_mass"])),
    }


def observed(run) -> dict:
    """The fracture run's own figures at its end (what the errors compare)."""
    from ti_sim.control import weighted_median_size
    size, elements = np.unique(np.asarray(run["fragment_sizes"]), return_counts=True)
    per_fragment = np.repeat(size, elements // size)  # a fragment of n elements appears n times
    return {"broken_bonds": run["broken"][-1], "elements_crushed": run["elements_crushed"],
            "debris_mass_kg": run["debris_mass"], "dust_mass_kg": run["dust_mass"],
            "fragments": int(len(per_fragment)), "largest_fragment": int(per_fragment.max(initial=0)),
            "median_fragment_elements": weighted_median_size(per_fragment),
            "ball_m": [float(c) for c in run["ball"]],
            "centre_of_mass_m": [float(c) for c in run["centre_of_mass"]]}


def _spread(values):
    return statistics.median(values), [min(values), max(values)]


# ----------------------------------------------------------------------------- the world's knobs
@contextlib.contextmanager
def substep(world, dt_max: float):
    """Run with substeps of at most dt_max s (what SolverConfig.dt_safety sets at build)."""
    saved = world.dt_max
    world.dt_max = float(dt_max)
    try:
        yield world
    finally:
        world.dt_max = saved


@contextlib.contextmanager
def unbreakable(world):
    """Bond limits (and crush thresholds) raised far out of reach, as World.settle does."""
    limits = world.limit.to_numpy()
    world.limit.from_numpy(limits * UNBREAKABLE)
    crush = world.crush_threshold.to_numpy() if world.crushing else None
    if crush is not None:
        world.crush_threshold.from_numpy(crush * UNBREAKABLE)
    try:
        yield world
    finally:
        world.limit.from_numpy(limits)
        if crush is not None:
            world.crush_threshold.from_numpy(crush)


@contextlib.contextmanager
def stiffness_scaled(world, scale: float, resettle=None):
    """The world as if built with Young's modulus times `scale`: bond stiffness times s,
    bond damping times sqrt(s) (same damping ratio), contact stiffness through the material's
    E, the stable substep over sqrt(s) (every stiffness in the Gershgorin bound scales with
    E, and so does every damping rate). `resettle()`, if given, settles it again from the unstressed packing (a softer wall
    sags more); everything is restored on exit. No recompilation."""
    saved = {"material": world.material, "dt_max": world.dt_max, "dt_limit": world.dt_limit,
             "omega_max": world.omega_max, "gamma_max": world.gamma_max,
             "stiffness": world.stiffness.to_numpy(),
             "damping": world.damping.to_numpy(), "u": world.initial["u"].copy(),
             "q": world.initial["q"].copy()}
    s = float(scale)
    world.material = dataclasses.replace(saved["material"],
                                         youngs_modulus=saved["material"].youngs_modulus * s)
    world.stiffness.from_numpy((saved["stiffness"] * s).astype(np.float32))
    world.damping.from_numpy((saved["damping"] * np.sqrt(s)).astype(np.float32))
    world.omega_max = saved["omega_max"] * np.sqrt(s)
    world.gamma_max = saved["gamma_max"] * np.sqrt(s)
    world.dt_limit = saved["dt_limit"] / np.sqrt(s)
    world.dt_max = saved["dt_max"] / np.sqrt(s)
    world.set_parameters()
    try:
        if resettle is not None:
            world.set_initial(np.zeros_like(saved["u"]), np.tile(np.float32([1, 0, 0, 0]), (world.n_elements, 1)))
            resettle()
        yield world
    finally:
        for name in ("material", "dt_max", "dt_limit", "omega_max", "gamma_max"):
            setattr(world, name, saved[name])
        world.stiffness.from_numpy(saved["stiffness"])
        world.damping.from_numpy(saved["damping"])
        world.set_parameters()
        world.set_initial(saved["u"], saved["q"])


def ball_at_contact(world, projectile, gap: float = BALL_GAP):
    """The projectile moved along its ballistic path (gravity only) until it is `gap` m from
    the nearest element of the world's rest state, thrown at t = 0 from there."""
    x = world.rest_position.to_numpy().astype(np.float64) + world.initial["u"]
    r = world.radius.to_numpy().astype(np.float64)
    g = np.asarray(world.solver.gravity, np.float64)
    p0, v0 = np.asarray(projectile.position, np.float64), np.asarray(projectile.velocity, np.float64)
    speed = max(float(np.linalg.norm(v0)), 1e-6)

    def clearance(t):
        c = p0 + v0 * t + 0.5 * g * t * t
        return float((np.linalg.norm(x - c, axis=1) - r).min()) - projectile.radius - gap

    if clearance(0.0) <= 0.0:
        raise ValueError("the projectile starts within the gap of the body")
    step, t = 0.5 * gap / speed, 0.0
    while clearance(t + step) > 0.0:
        t += step
        if t > 10.0:
            raise ValueError("the projectile never reaches the body")
    lo, hi = t, t + step
    for _ in range(50):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if clearance(mid) > 0.0 else (lo, mid)
    return dataclasses.replace(projectile, position=tuple(map(float, p0 + v0 * lo + 0.5 * g * lo * lo)),
                               velocity=tuple(map(float, v0 + g * lo)), time=0.0)


def run_frames(world, frames: int, ball=None, positions: bool = False, outcome: bool = False,
               frame_dt: float = FRAME_DT) -> dict:
    """Reset the world (and its dust), throw `ball` at t = 0, run `frames` frames the way
    Shot.step does. Per frame: ms (sim + dust), ms_sim, broken bonds at its end (and the
    element positions with `positions`); with `outcome`, the final aggregates."""
    import taichi as ti
    world.reset()
    dust = world.dust
    if dust is not None:
        dust.clear()
    if ball is not None:
        world.throw(ball)
    out = {"ms": [], "ms_sim": [], "broken": [], "positions": [],
           "start": world.state()["x"] if positions else None}
    for _ in range(frames):
        ti.sync()
        started = time.perf_counter()
        before = world.time
        world.advance(frame_dt)
        ti.sync()
        sim = time.perf_counter()
        if dust is not None and dust.has_dust():
            dust.mark_solids(world)
            dust.step(world.time - before)
            ti.sync()
        done = time.perf_counter()
        out["ms"].append(1e3 * (done - started))
        out["ms_sim"].append(1e3 * (sim - started))
        out["broken"].append(int(world.broken_count.to_numpy().sum()))
        if positions:
            out["positions"].append(world.state()["x"])
    out["substeps_per_frame"], out["dt"] = world.substeps_for(frame_dt)
    if outcome:
        state, stats = world.state(), world.stats()
        alive = world.alive.to_numpy().astype(bool)
        mass = world.mass.to_numpy().astype(np.float64) * alive
        out.update(
            fragment_sizes=fragment_sizes(world.bond_pair.to_numpy()[:world.n_bonds],
                                          state["bond_state"] == 0, alive),
            debris_mass=stats.mass_debris,
            dust_mass=dust.mass_balance()["injected"] if dust is not None else stats.mass_dust,
            ball=state["proj_x"][0].astype(np.float64) if ball is not None else np.zeros(3),
            centre_of_mass=(state["x"] * mass[:, None]).sum(0) / mass.sum(),
            elements_crushed=stats.elements_crushed)
    return out


# ----------------------------------------------------------------------------- simulation sweeps
def simulation_rows(scene):
    from ti_sim.build import build_simulation, settle_in_place
    built = build_simulation(scene)
    world, packing = built.world, built.packing
    anchored = scene.anchored(packing.positions)
    default_dt = world.dt_max
    # the configured fraction (an explicit SolverConfig.dt is shown as its fraction of the limit)
    default_safety = scene.solver.dt_safety if scene.solver.dt is None else default_dt / world.dt_limit
    ball = ball_at_contact(world, scene.projectiles[0])
    note(f"accuracy: {scene.name}: {world.n_elements} elements, {world.n_bonds} bonds, default "
         f"dt {default_dt:.3g} s (dt_safety {default_safety:g}), ball {BALL_GAP * 1e3:g} mm from the wall")

    def fracture(label, thrown=ball):
        run = run_frames(world, FRACTURE_FRAMES, thrown, outcome=True)
        note(f"  {label}: fracture {run['substeps_per_frame']} substeps/frame, "
             f"{statistics.median(run['ms']):.0f} ms/frame, {run['broken'][-1]} bonds broken")
        return run

    def elastic():
        with unbreakable(world):
            return run_frames(world, ELASTIC_FRAMES, ball, positions=True)

    note("accuracy: warm-up (compiles the world and the dust grid) ...")
    run_frames(world, 2, ball)
    reference_dt = default_dt / REFERENCE_DIVISOR
    with substep(world, reference_dt):
        note(f"accuracy: reference at dt / {REFERENCE_DIVISOR} = {reference_dt:.3g} s ...")
        ref_elastic, ref_fracture = elastic(), fracture("reference")
    runs = {}
    for safety in sorted(set(DT_SAFETY) | {default_safety}, reverse=True):
        with substep(world, safety * world.dt_limit):
            runs[("dt_safety", safety)] = (elastic(), fracture(f"dt_safety {safety:g}"))
    floors = []
    for nudge in NUDGES:
        nudged = dataclasses.replace(ball, position=tuple(np.add(ball.position, nudge)))
        floors.append(fracture_errors(fracture(f"chaos floor, ball nudged {nudge} m", nudged),
                                      runs[("dt_safety", default_safety)][1]))
    runs[("stiffness_scale", 1.0)] = runs[("dt_safety", default_safety)]
    for scale in STIFFNESS_SCALES:
        if scale == 1.0:
            continue
        with stiffness_scaled(world, scale, lambda: settle_in_place(world, packing, anchored, scene.settle_time)):
            runs[("stiffness_scale", scale)] = (elastic(), fracture(f"stiffness x {scale:g}"))

    rows = []
    spacing = scene.spacing
    for (knob, value), (el, fr) in runs.items():
        default = value == (default_safety if knob == "dt_safety" else 1.0)
        ms, spread = _spread(fr["ms"])
        errs = elastic_errors(el, ref_elastic, spacing)
        rows.append({"knob": knob, "value": value, "default": default, "reference": False,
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
    floor = {k: statistics.mean(f[k] for f in floors) for k in FRACTURE_MEASURES}
    info = {"scene": scene.name, "elements": world.n_elements, "bonds": world.n_bonds,
            "spacing_m": spacing, "dt_limit_s": world.dt_limit, "default_dt_s": default_dt,
            "default_dt_safety": default_safety, "youngs_modulus_pa": scene.material.youngs_modulus,
            "reference_dt_s": reference_dt, "ball": dataclasses.asdict(ball),
            "elastic_frames": ELASTIC_FRAMES, "fracture_frames": FRACTURE_FRAMES,
            "fracture_measures": FRACTURE_MEASURES, "chaos_floor": floor, "chaos_floor_runs": floors,
            "reference_broken_bonds": ref_fracture["broken"],
            "reference_elastic_motion_m": [position_rms(x, ref_elastic["start"])
                                           for x in ref_elastic["positions"]]}
    return rows, info


# ----------------------------------------------------------------------------- dust sweeps
def source_kernel(centre=(0.0, 0.5, 0.0), velocity=(2.0, 1.0, 0.0), radius=SOURCE_RADIUS,
                  points=SOURCE_POINTS):
    """bench/dust.py's source (1 kg a call at 0.5 m, moving at (2, 1, 0) m/s) spread evenly
    over the lattice points of a ball of `radius` (SOURCE_RADIUS says why)."""
    import taichi as ti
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
    import taichi as ti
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
    import taichi as ti
    from bench import dust as dust_bench
    from ti_sim.config import DustConfig
    from ti_sim.dust import DustGrid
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
    import taichi as ti
    from bench import volume as volume_bench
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


# ----------------------------------------------------------------------------- why the defaults
def _find(rows, knob, value=None, default=None):
    for r in rows:
        if r["knob"] == knob and not r.get("reference") and (value is None or r["value"] == value) \
                and (default is None or r["default"] == default):
            return r
    return None


CHEAPER_WHEN_LARGER = ("dt_safety", "stiffness_scale")


def _neighbours(rows, knob):
    """(cheaper setting, default, dearer setting) of a sweep, by value (ms can be noisy)."""
    sign = -1 if knob in CHEAPER_WHEN_LARGER else 1
    sweep = sorted((r for r in rows if r["knob"] == knob and not r.get("reference")),
                   key=lambda r: sign * r["value"])
    k = next(i for i, r in enumerate(sweep) if r["default"])
    return (sweep[k - 1] if k > 0 else None), sweep[k], (sweep[k + 1] if k + 1 < len(sweep) else None)


SHORT = {"broken_bonds_l1": "broken-bond curve", "fragment_w1_log10": "fragment sizes",
         "debris_mass_rel": "debris mass", "dust_mass_rel": "dust mass", "ball_m": "ball centre",
         "centre_of_mass_m": "centre of mass", "mass_l1": "dust mass L1 per block",
         "residual": "divergence residual"}


def _over_floor(row, floor) -> dict:
    return {k: row["errors"][k] / floor[k] if floor[k] > 0 else float("inf") for k in floor}


def _fewer(row, default) -> str:
    """The substep saving of `row` against the default, from the counts (the ms of a shared
    machine are noisy; the counts are what the knob changes)."""
    saved = 1.0 - row["substeps_per_frame"] / default["substeps_per_frame"]
    return f"{100 * saved:.0f}% fewer substeps"


def why_defaults(rows, sim, dust, render) -> dict:
    """One sentence per knob, from the measurements: what the default costs and errs, and
    what the neighbouring settings would change."""
    out = {}
    cheaper, d, dearer = _neighbours(rows, "dt_safety")
    floor = sim["chaos_floor"]
    ratios = _over_floor(d, floor)
    above = {k: v for k, v in ratios.items() if v > 2.0}
    text = (f"dt_safety {d['value']:g} of the Gershgorin limit: {d['substeps_per_frame']} substeps and "
            f"{d['ms']:.0f} ms per frame, impact position error {d['error']:.2g} m "
            f"({d['position_rms_over_spacing']:.1e} of the spacing)")
    if dearer:
        text += f"; {dearer['value']:g} costs {dearer['ms'] / d['ms']:.1f}x for {dearer['error']:.2g} m"
    if not above:
        text += ("; after fracture every aggregate error is within 2x of the chaos floor (the mean effect of "
                 "a 0.1 mm nudge of the ball), so a smaller dt buys nothing measurable there")
    else:
        text += "; after fracture " + ", ".join(f"{SHORT[k]} {v:.1f}x" for k, v in above.items()) + \
                " the chaos floor"
        if dearer:
            text += f" ({dearer['value']:g}: " + ", ".join(
                f"{_over_floor(dearer, floor)[k]:.1f}x" for k in above) + ")"
    if cheaper:
        worst = max(_over_floor(cheaper, floor).items(), key=lambda kv: kv[1])
        text += (f"; {cheaper['value']:g} takes {_fewer(cheaper, d)} ({cheaper['ms']:.0f} ms) with no margin "
                 f"under the stability bound ({SHORT[worst[0]]} {worst[1]:.1f}x the floor)")
    out["dt_safety"] = text + "."
    soft = sorted((r for r in rows if r["knob"] == "stiffness_scale" and r["value"] < 1), key=lambda r: -r["value"])
    d = _find(rows, "stiffness_scale", default=True)
    if soft:
        s = soft[0]
        out["stiffness_scale"] = (
            f"1 (the scene's E = {sim['youngs_modulus_pa']:.3g} Pa, already soft for a stable step "
            f"near 1e-4 s): E x {s['value']:g} takes {_fewer(s, d)} ({s['ms']:.0f} vs {d['ms']:.0f} ms) but "
            f"moves the impact {s['error']:.2g} m RMS (default dt: {d['error']:.2g} m) and changes the "
            f"fracture (broken-bond curve {s['errors']['broken_bonds_l1']:.2f} vs "
            f"{d['errors']['broken_bonds_l1']:.2f}); a model change, its error does not vanish with dt.")
    for knob, measure in (("dust_resolution", "mass_l1"), ("pressure_iterations", "residual")):
        cheaper, d, dearer = _neighbours(rows, knob)
        text = f"{d['value']}: {d['ms']:.0f} ms per dust frame, {SHORT[measure]} {d['error']:.2g}"
        for other in (cheaper, dearer):
            if other:
                text += f"; {other['value']}: {other['ms']:.0f} ms, {other['error']:.2g}"
        out[knob] = text + "."
    for knob in ("hull_samples", "slices"):
        cheaper, d, dearer = _neighbours(rows, knob)
        text = f"{d['value']} per grid diagonal" if knob == "hull_samples" else f"{d['value']} slices"
        if knob == "hull_samples":
            step = render["target_step_cells"]
            text += f" (a step of {step:g} cell{'' if step == 1 else 's'})"
        text += f": {d['ms']:.0f} ms at {d['res']}, image RMSE {d['error']:.2g}"
        for other in (cheaper, dearer):
            if other:
                text += f"; {other['value']}: {other['ms']:.0f} ms, {other['error']:.2g}"
        out[knob] = text + "."
    return out


# ----------------------------------------------------------------------------- output
def print_table(rows, sim, dust, render):
    floor = sim["chaos_floor"]
    print(f"simulation: {sim['scene']} ({sim['elements']} elements), reference dt {sim['reference_dt_s']:.3g} s "
          f"(default / {REFERENCE_DIVISOR}); ms per 1/30 s frame (sim + dust), median [min, max] over "
          f"{sim['fracture_frames']} frames")
    print("  elastic: position RMS, largest over the impact's frame ends (bonds unbreakable); after fracture "
          f"({sim['fracture_frames']} frames): bonds = broken-bond curve L1, frag = fragment sizes W1 of log10 "
          "(decades), debris/dust = mass rel., ball = ball centre")
    head = (f"  {'knob':<16}{'value':>7} {'dt s':>9} {'sub':>5} {'ms':>7} {'[min, max]':>15} {'elastic m':>10} "
            f"{'/spacing':>9} {'bonds':>7} {'frag':>6} {'debris':>7} {'dust':>7} {'ball m':>8}")
    print(f"  (the reference's elements move {sim['reference_elastic_motion_m'][-1]:.3g} m RMS in the "
          f"{sim['elastic_frames']} elastic frames; spacing {sim['spacing_m']:g} m)")
    print(head)
    for knob in ("dt_safety", "stiffness_scale"):
        for r in sorted((r for r in rows if r["knob"] == knob), key=lambda r: -r["value"]):
            e = r.get("errors")
            mark = "*" if r["default"] else ("R" if r["reference"] else " ")
            cells = (f"{r['error']:10.2e} {r.get('position_rms_over_spacing', 0.0):9.1e} "
                     f"{e['broken_bonds_l1']:7.3f} {e['fragment_w1_log10']:6.3f} {e['debris_mass_rel']:7.3f} "
                     f"{e['dust_mass_rel']:7.3f} {e['ball_m']:8.1e}") if e else f"{'(reference)':>10}"
            print(f" {mark}{knob:<16}{r['value']:>7g} {r['dt']:9.3g} {r['substeps_per_frame']:5d} {r['ms']:7.0f} "
                  f"[{r['ms_spread'][0]:6.0f},{r['ms_spread'][1]:6.0f}] {cells}")
    top = {k: max(f[k] for f in sim["chaos_floor_runs"]) for k in floor}
    print(f"  chaos floor, 0.1 mm ball nudges at the default dt, mean (largest) of {len(sim['chaos_floor_runs'])}: "
          + ", ".join(f"{name} {floor[k]:.3f} ({top[k]:.3f})" for name, k in
                      (("bonds", "broken_bonds_l1"), ("frag", "fragment_w1_log10"), ("debris", "debris_mass_rel"),
                       ("dust", "dust_mass_rel"), ("ball m", "ball_m"))))
    print(f"\ndust: {dust['workload']}, {dust['frames']} frames; reference {dust['resolution_reference'][0]} cells / "
          f"{dust['resolution_reference'][1]} iterations (resolution), {dust['iteration_reference']} iterations "
          f"(iterations); ms per DustGrid.step, median [min, max]")
    print(f"  mass L1: mass per {dust['block_m']:g} m block; density L1: on the reference's cells; both over "
          "the reference's mass")
    print(f"  {'knob':<20}{'value':>6} {'iters':>6} {'ms':>8} {'[min, max]':>17} {'mass L1':>10} {'density L1':>11} "
          f"{'centroid m':>11} {'residual':>10} {'mass rel':>9}")
    for knob in ("dust_resolution", "pressure_iterations"):
        for r in sorted((r for r in rows if r["knob"] == knob), key=lambda r: r["value"]):
            mark = "*" if r["default"] else ("R" if r["reference"] else " ")
            print(f" {mark}{knob:<20}{r['value']:>6} {r['iterations']:>6} {r['ms']:8.1f} "
                  f"[{r['ms_spread'][0]:7.1f},{r['ms_spread'][1]:7.1f}] {r['mass_l1']:10.3e} {r['density_l1']:11.3e} "
                  f"{r['centroid_m']:11.3e} {r['residual']:10.2e} {r['mass_rel']:9.2e}")
    rerun = dust["reference_rerun"]
    print(f"  the resolution reference run again: mass L1 {rerun['mass_l1']:.2e}, density L1 "
          f"{rerun['density_l1']:.2e} (float atomics make reruns differ slightly)")
    print(f"\nrendering: {render['workload']}; image RMSE against {render['reference_samples']} samples; "
          f"ms median of renders")
    print(f"  {'knob':<14}{'value':>6} {'ms':>8} {'rmse':>10} {'max error':>10}")
    for knob in ("hull_samples", "slices"):
        for r in sorted((r for r in rows if r["knob"] == knob), key=lambda r: r["value"]):
            mark = "*" if r["default"] else " "
            print(f" {mark}{knob:<14}{r['value']:>6} {r['ms']:8.1f} {r['error']:10.2e} {r['max_error']:10.4f}")
    print("\n(* default, R reference)")


def plot(rows, sim, dust, path):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, axes = plt.subplots(2, 3, figsize=(17, 10))
    spacing, floor, rerun = sim["spacing_m"], sim["chaos_floor"], dust["reference_rerun"]
    sim_curves = (("elastic position RMS / spacing", lambda r: r["error"] / spacing, None),
                  ("broken-bond curve L1", lambda r: r["errors"]["broken_bonds_l1"], floor["broken_bonds_l1"]),
                  ("fragment sizes W1 (log10)", lambda r: r["errors"]["fragment_w1_log10"],
                   floor["fragment_w1_log10"]),
                  ("debris mass rel.", lambda r: r["errors"]["debris_mass_rel"], floor["debris_mass_rel"]),
                  ("dust mass rel.", lambda r: r["errors"]["dust_mass_rel"], floor["dust_mass_rel"]),
                  ("ball centre / spacing", lambda r: r["errors"]["ball_m"] / spacing, floor["ball_m"] / spacing))
    dust_curves = (("mass per coarsest cell L1 / mass", lambda r: r["mass_l1"], rerun["mass_l1"]),
                   ("density L1 on the reference's cells / mass", lambda r: r["density_l1"], rerun["density_l1"]),
                   ("divergence residual", lambda r: r["residual"], None))
    image = (("image RMSE", lambda r: r["error"], None),)
    panels = (("dt_safety", "simulation: dt_safety (substep)", sim_curves),
              ("stiffness_scale", "simulation: stiffness scale (model change)", sim_curves),
              ("dust_resolution", "dust: grid resolution", dust_curves),
              ("pressure_iterations", "dust: pressure iterations", dust_curves),
              ("hull_samples", "rendering: hull samples per diagonal", image),
              ("slices", "rendering: slice count", image))
    for ax, (knob, title, curves) in zip(axes.ravel(), panels):
        sweep = sorted((r for r in rows if r["knob"] == knob and not r["reference"]), key=lambda r: r["ms"])
        for k, (label, value, floor_value) in enumerate(curves):
            colour = f"C{k}"
            points = [(r["ms"], value(r), r) for r in sweep if value(r) > 0]
            if not points:
                continue
            ax.loglog([p[0] for p in points], [p[1] for p in points], "o-", color=colour, label=label, ms=4)
            for x, y, r in points:
                ax.annotate(f"{r['value']:g}", (x, y), fontsize=6, xytext=(3, 2), textcoords="offset points")
                if r["default"]:
                    ax.plot([x], [y], "*", color=colour, ms=14, mec="k")
            if floor_value and floor_value > 0 and knob != "pressure_iterations":
                ax.axhline(floor_value, color=colour, ls=":", lw=1)
        d = next(r for r in sweep if r["default"])
        ax.axvline(d["ms"], color="0.5", lw=0.8, ls="--")
        ax.annotate(f"default {d['value']:g}", (d["ms"], 1.0), xycoords=("data", "axes fraction"), fontsize=8,
                    xytext=(3, -12), textcoords="offset points")
        ax.set(title=title, xlabel="ms per frame" if knob not in ("hull_samples", "slices") else "ms per render",
               ylabel="error against the reference")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6.5, loc="best", framealpha=0.6)
    fig.suptitle("time against error (dotted: the floor, a 0.1 mm nudge of the ball after fracture, a rerun of "
                 "the dust reference; star: the default)", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def run(args=None):
    arch = ensure_taichi()
    from scenes import get_scene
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
    rows = sim_rows + dust_part + render_part
    why = why_defaults(rows, sim, dust, render)
    for r in rows:
        if r["default"]:
            r["why_default"] = why.get(r["knob"], "")
    out = {"suite": "accuracy", "machine": machine_name(), "arch": arch,
           "when": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
           "seconds": time.perf_counter() - started, "seconds_by_part": parts, "simulation": sim, "dust": dust, "render": render,
           "why_default": why, "rows": rows}
    os.makedirs(RESULTS, exist_ok=True)
    with open(os.path.join(RESULTS, "accuracy.json"), "w") as f:
        json.dump(out, f, indent=1, default=_jsonable)
    plot(rows, sim, dust, os.path.join(RESULTS, "accuracy.png"))
    print_table(rows, sim, dust, render)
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
    sys.path.insert(0, ROOT)
    run()
