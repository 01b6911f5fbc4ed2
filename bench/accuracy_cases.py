"""The measures and knobs of `bench accuracy` (bench/accuracy.py says what it sweeps), shared
with tests/test_bench_accuracy.py: the error measures (positions, curves, fragment sizes, dust
fields), the knobs applied to a built World (unbreakable bonds, sleep speed, scaled stiffness), the ball
placed just before contact, the frame runner (Simulation.step_frame), and the isolated
contact bounce (shared with tests/test_contacts.py).
"""
import contextlib
import dataclasses

import numpy as np
from scipy.ndimage import map_coordinates
from scipy.stats import wasserstein_distance

from ti_sim.config import MaterialConfig, SolverConfig
from ti_sim.control import fragments, weighted_median_size
from ti_sim.packing import loose_spheres
from ti_sim.world import World

FRAME_DT = 1.0 / 30.0
BALL_GAP = 0.005
"""m between the ball and the nearest element when a run starts."""
UNBREAKABLE = 1e6
"""Factor on the bond limits and crush thresholds of the runs with unbreakable bonds."""
BOUNCE_RADIUS = 0.05
"""m, the spheres of the contact bounces."""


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
    return float(wasserstein_distance(np.log10(sizes), np.log10(reference)))


def fragment_sizes(bonds, intact, alive) -> np.ndarray:
    """Element-weighted fragment sizes: for each live element, the element count of its
    fragment (connected components of the intact bonds, ti_sim.control.fragments)."""
    alive = np.asarray(alive, bool)
    labels = fragments(len(alive), np.asarray(bonds), np.asarray(intact, bool))
    counts = np.bincount(labels[alive], minlength=labels.max() + 1)
    return counts[labels[alive]]


def resampled(density, lower, h, points) -> np.ndarray:
    """Trilinear samples of a cell-centred field (cells of edge h from `lower`) at points
    (P, 3), clamped to the outermost cell centres."""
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
    size, elements = np.unique(np.asarray(run["fragment_sizes"]), return_counts=True)
    per_fragment = np.repeat(size, elements // size)  # a fragment of n elements appears n times
    return {"broken_bonds": run["broken"][-1], "elements_crushed": run["elements_crushed"],
            "elements_asleep": run["elements_asleep"],
            "debris_mass_kg": run["debris_mass"], "dust_mass_kg": run["dust_mass"],
            "fragments": int(len(per_fragment)), "largest_fragment": int(per_fragment.max(initial=0)),
            "median_fragment_elements": weighted_median_size(per_fragment),
            "ball_m": [float(c) for c in run["ball"]],
            "centre_of_mass_m": [float(c) for c in run["centre_of_mass"]]}


# ----------------------------------------------------------------------------- the world's knobs
@contextlib.contextmanager
def unbreakable(world):
    """Bond limits (and crush thresholds) raised far out of reach (the runs whose reference must not break)."""
    limits = world.model.limit.to_numpy()
    world.model.limit.from_numpy(limits * UNBREAKABLE)
    crush = world.model.crush_threshold.to_numpy() if world.crushing else None
    if crush is not None:
        world.model.crush_threshold.from_numpy(crush * UNBREAKABLE)
    try:
        yield world
    finally:
        world.model.limit.from_numpy(limits)
        if crush is not None:
            world.model.crush_threshold.from_numpy(crush)


@contextlib.contextmanager
def sleep_speed(world, speed: float):
    """The world with SolverConfig.sleep_speed = `speed` (0: nothing falls asleep; every
    reset wakes all), restored on exit; a run-time parameter, no recompilation. A world built
    without sleeping cannot be given it."""
    if speed > 0.0 and not world.sleeping:
        raise ValueError("this world was built with sleep_speed 0: its sleep stage is compiled out")
    before = world.model.parameters.values["sleep_speed"]
    world.model.parameters.set(sleep_speed=float(speed))
    try:
        yield world
    finally:
        world.model.parameters.set(sleep_speed=before)


@contextlib.contextmanager
def stiffness_scaled(world, scale: float, resettle=None):
    """The world as if built with Young's modulus times `scale` (World.set_material: bond
    stiffness times s, bond damping times sqrt(s), contact stiffness through the material's E,
    the stable substep over sqrt(s)). `resettle()`, if given, settles it again from the
    unstressed packing (a softer wall sags more); everything is restored on exit. No
    recompilation."""
    material = world.material
    initial = {"u": world.initial["u"].copy(), "q": world.initial["q"].copy()}
    world.set_material(dataclasses.replace(material, youngs_modulus=material.youngs_modulus * float(scale)))
    try:
        if resettle is not None:
            world.set_initial(np.zeros_like(initial["u"]), np.tile(np.float32([1, 0, 0, 0]), (world.n_elements, 1)))
            resettle()
        yield world
    finally:
        world.set_material(material)
        world.set_initial(initial["u"], initial["q"])


def ball_at_contact(world, projectile, gap: float = BALL_GAP):
    """The projectile moved along its ballistic path (gravity only) until it is `gap` m from
    the nearest element of the world's rest state, thrown at t = 0 from there."""
    x = world.model.host["rest_position"].astype(np.float64) + world.initial["u"]
    r = world.model.radius.to_numpy().astype(np.float64)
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


def run_frames(sim, frames: int, ball=None, positions: bool = False, outcome: bool = False,
               frame_dt: float = FRAME_DT, dt_max: float | None = None) -> dict:
    """Reset the simulation (its dust too), schedule `ball` at t = 0 (nothing else), and run
    `frames` frames of Simulation.step_frame in substeps of at most dt_max (default: the
    world's own). Per frame: ms (sim + dust), ms_sim, broken bonds at its end (and the element
    positions with `positions`); with `outcome`, the final aggregates."""
    world = sim.world
    sim.set_projectiles(() if ball is None else (ball,))
    sim.reset()
    out = {"ms": [], "ms_sim": [], "broken": [], "positions": [],
           "start": world.read_state()["x"] if positions else None}
    for _ in range(frames):
        step = sim.step_frame(frame_dt, dt_max=dt_max)
        out["ms"].append(step.ms_sim + step.ms_dust)
        out["ms_sim"].append(step.ms_sim)
        out["broken"].append(int(world.state.broken_count.to_numpy().sum()))
        if positions:
            out["positions"].append(world.read_state()["x"])
    out["substeps_per_frame"], out["dt"] = world.substeps_for(frame_dt, dt_max)
    if outcome:
        dust = sim.dust
        state, stats = world.read_state(), world.stats()
        alive = world.state.alive.to_numpy().astype(bool)
        mass = world.model.mass.to_numpy().astype(np.float64) * alive
        out.update(
            fragment_sizes=fragment_sizes(world.model.host["bond_pair"],
                                          state["bond_state"] == 0, alive),
            debris_mass=stats.mass_debris,
            dust_mass=dust.mass_balance()["injected"] if dust is not None else stats.mass_dust,
            ball=state["proj_x"][0].astype(np.float64) if ball is not None else np.zeros(3),
            centre_of_mass=(state["x"] * mass[:, None]).sum(0) / mass.sum(),
            elements_crushed=stats.elements_crushed, elements_asleep=stats.elements_asleep)
    return out


# ----------------------------------------------------------------------------- contact bounces
def bounce_world(pair: str, material=None) -> World:
    """An isolated contact without gravity: "sphere-ground" (one sphere over the ground) or
    "sphere-sphere" (two spheres, no ground), of BOUNCE_RADIUS."""
    material = material or MaterialConfig()
    if pair == "sphere-ground":
        return World(loose_spheres([[0.0, 0.3, 0.0]], BOUNCE_RADIUS), material, SolverConfig(gravity=(0.0, 0.0, 0.0)))
    return World(loose_spheres([[0.0, 0.0, 0.0], [0.2, 0.0, 0.0]], BOUNCE_RADIUS), material,
                 SolverConfig(gravity=(0.0, 0.0, 0.0), ground=False))


def bounce(world, gap: float, duration: float = 0.05, dt_max=None) -> float:
    """Reset a bounce_world, start its contact `gap` m apart at 1 m/s approach (the ground) or
    1 m/s each (two spheres), advance `duration` s in substeps of at most dt_max (default: the
    solver's own); the rebound speed over the approach speed."""
    world.reset()
    r = BOUNCE_RADIUS
    if world.n_elements == 1:
        world.set_state(x=np.array([[0.0, r + gap, 0.0]], np.float32), v=np.array([[0.0, -1.0, 0.0]], np.float32))
    else:
        world.set_state(x=np.array([[0.0, 0.0, 0.0], [2 * r + gap, 0.0, 0.0]], np.float32),
                        v=np.array([[1.0, 0.0, 0.0], [-1.0, 0.0, 0.0]], np.float32))
    world.advance(duration, dt_max=dt_max)
    v = world.read_state()["v"]
    return float(v[0, 1]) if world.n_elements == 1 else float(v[1, 0] - v[0, 0]) / 2.0
