"""The cases of `bench stress`, at two sizes: `full` (what the suite runs) and `small` (what
tests/test_stress.py runs): violent inputs to the `wall` scene and bodies of its material, the
zero-thickness meshes, and the soak. The stable-dt bisections are in bench/stress_dt.py; the
suite (bench/stress.py) runs each case in a fresh process and reports it.

Sizes: `full` is the `wall` scene as `render` builds it (3,000 elements, settled, crushing and
dust on); `small` is a 1.0 x 1.0 x 0.3 m box of the same material, spacing and anchoring (300
elements), crushing on, no dust, not settled. Every run steps display frames of FRAME_DT with
Simulation.step_frame, as the window and the renderer do.
"""
import dataclasses
import math
import os
import re
import subprocess
import sys
import tempfile
import time

import numpy as np
import taichi as ti
import trimesh

from bench.report import spread
from bench.sim import box_mesh
from scenes import get_scene
from scenes.wall import HEIGHT, SCENE, THICKNESS, WIDTH
from ti_sim import bonds as bondlib
from ti_sim.build import CACHE_DIR, build_packing, build_simulation
from ti_sim.config import ConfigError, Projectile, SimulationError, SolverConfig, replace
from ti_sim.packing import loose_spheres, pack_mesh
from ti_sim.simulation import Simulation
from ti_sim.world import World

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FRAME_DT = 1.0 / 30.0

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
ELEMENT_NAMED = re.compile(r"\b(element|projectile|debris piece) (\d+)\b")


# ----------------------------------------------------------------------------- helpers
def rss_mb() -> float:
    """Resident memory of this process now (VmRSS), MB."""
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    return float("nan")


def box_packing(extents, spacing, seed=0):
    """A jittered packing of a box standing on the ground (cached like the scenes')."""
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
    g = world.model.gravity.to_numpy().astype(np.float64)
    active = world.state.proj_active.to_numpy().astype(bool)
    x = world.state.proj_x.to_numpy()[active].astype(np.float64)
    m = world.state.proj_mass.to_numpy()[active].astype(np.float64)
    ball_potential = float(-(m[:, None] * x * g).sum()) if len(m) else 0.0
    return s.kinetic_energy + s.elastic_energy + s.gravity_energy + ball_potential, s


def state_finite(world) -> bool:
    s = world.read_state()
    return bool(all(np.isfinite(s[k]).all() for k in ("x", "v", "q", "w"))
                and np.isfinite(s["proj_x"][s["proj_active"] != 0]).all())


def dust_finite(dust) -> bool:
    if dust is None:
        return True
    return bool(np.isfinite(dust.density.to_numpy()).all() and np.isfinite(dust.velocity.to_numpy()).all())


def first_substep(world, dt=None):
    """One substep of dt (default: dt_max), so that World.stats holds the energies of the
    t = 0 state."""
    dt = dt or world.dt_max
    world.substep(dt, world.time, 0.0)
    world.time += dt


def perturbation(n, seed=0, speed=1e-3, spin=1e-2):
    """A small random velocity and spin per element (the stable-dt trials' start)."""
    rng = np.random.default_rng(seed)
    return (rng.normal(0.0, speed, (n, 3)).astype(np.float32),
            rng.normal(0.0, spin, (n, 3)).astype(np.float32))


# ----------------------------------------------------------------------------- violent cases
def wall_simulation(size, crush=None, solver_changes=None):
    """(simulation, ball radius, wall half thickness) for the violent cases (the module
    docstring says what `full` and `small` are); no projectiles scheduled."""
    scene = get_scene("wall")
    solver = replace(scene.solver, **(solver_changes or {}))
    crush = crush if crush is not None else scene.crush
    if size == "full":
        scene = dataclasses.replace(scene, solver=solver, crush=crush, projectiles=())
        return build_simulation(scene), get_scene("wall").projectiles[0].radius, THICKNESS / 2
    packing = box_packing((1.0, 1.0, 0.3), scene.spacing)
    world = World(packing, scene.material, solver, kinematic=scene.anchored(packing.positions),
                  crush=crush)
    return Simulation(world, packing=packing), 0.15, 0.15


def ball_for(size, speed_factor=1.0, radius=None, inside=False, gap=0.05):
    """The wall's ball (steel, 8 m/s along +z, slightly upward) x speed_factor, starting `gap`
    in front of the face (or at the wall's mid-plane when inside)."""
    aim = SCENE.projectiles[0]
    radius = radius if radius is not None else (aim.radius if size == "full" else 0.15)
    x, y = (aim.position[0], aim.position[1]) if size == "full" else (0.0, 0.5)
    half = 0.15
    z = 0.0 if inside else -(half + radius + gap)
    velocity = (0.0, 0.0, 0.0) if inside else tuple(speed_factor * c for c in aim.velocity)
    return Projectile(position=(x, y, z), velocity=velocity, radius=radius, density=aim.density)


def run_frames(sim, frames, max_substeps=None, before_frame=None, stop_when=None, dt_max=None):
    """Step `frames` display frames (Simulation.step_frame, in substeps of at most dt_max,
    default the solver's), tracking the mechanical energy; a SimulationError or ConfigError
    ends the run and is recorded."""
    world = sim.world
    record = {"frames_run": 0, "error": None, "error_type": None, "ms_per_frame": [],
              "energy": [], "substeps": []}
    try:
        first_substep(world, dt_max)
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
            record["substeps"].append(sim.step_frame(FRAME_DT, max_substeps=max_substeps, dt_max=dt_max).substeps)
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


def summarise(record, sim):
    """Outcome of a violent run: 'stopped' (a clear error), 'bounded', 'energy grew' or
    'non-finite (silent)', with the energy ratio and the totals."""
    world, dust = sim.world, sim.dust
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
    sim, radius, half = wall_simulation(size)
    world = sim.world
    ball = ball_for(size, factor)
    world.throw(ball)  # at t = 0, before the energy of the start is taken
    frames = frames or (20 if size == "full" else 8)
    record = run_frames(sim, frames)
    out = summarise(record, sim)
    s = world.read_state()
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
    world = World(loose_spheres(pile_positions(100, 0.05, 2.0), 0.05), SCENE.material, SolverConfig())
    sim = Simulation(world)
    record = run_frames(sim, frames or (60 if size == "full" else 36))
    out = summarise(record, sim)
    speeds = np.linalg.norm(world.read_state()["v"].astype(np.float64), axis=1)
    out.update(dt=world.dt_max, dt_limit=world.dt_limit, element_speed_max_end=float(speeds.max()),
               highest_element_end=float(world.read_state()["x"][:, 1].max()),
               impact_speed=math.sqrt(2 * 9.81 * (2.0 - 0.05)))
    return out


def case_overlap(size, frames=None):
    shape = (6, 6, 6) if size == "full" else (5, 4, 5)
    world = World(loose_spheres(overlap_lattice(shape, 0.05, 0.5, 1.0), 0.05), SCENE.material, SolverConfig())
    sim = Simulation(world)
    record = run_frames(sim, frames or (30 if size == "full" else 12))
    out = summarise(record, sim)
    speeds = np.linalg.norm(world.read_state()["v"].astype(np.float64), axis=1)
    out.update(overlap_of_radius=0.5, element_speed_max_end=float(speeds.max()), dt=world.dt_max)
    return out


def case_inside(size, frames=None):
    sim, radius, half = wall_simulation(size)
    world = sim.world
    world.throw(ball_for(size, inside=True))
    record = run_frames(sim, frames or (20 if size == "full" else 8))
    out = summarise(record, sim)
    speeds = np.linalg.norm(world.read_state()["v"].astype(np.float64), axis=1)
    out.update(element_speed_max_end=float(speeds.max()), elements_moving=int((speeds > 1.0).sum()))
    return out


def case_debris_capacity(size, capacity=None, frames=None):
    capacity = capacity or (16 if size == "full" else 4)
    sim, radius, half = wall_simulation(size, crush=dataclasses.replace(SCENE.crush, debris_capacity=capacity))
    # small: the 0.15 m ball needs 10x the speed to crush elements of the small wall
    sim.world.throw(ball_for(size, 1.0 if size == "full" else 10.0))
    record = run_frames(sim, frames or (15 if size == "full" else 6))
    out = summarise(record, sim)
    out["debris_capacity"] = capacity
    return out


def case_grid_capacity(size, name="cell_capacity", capacity=2, frames=None):
    sim, radius, half = wall_simulation(size, solver_changes={name: capacity})
    sim.world.throw(ball_for(size, 1.0 if size == "full" else 3.0))
    record = run_frames(sim, frames or (15 if size == "full" else 6))
    out = summarise(record, sim)
    out[name] = capacity
    return out


def case_break_log(size, capacity=8, frames=None):
    sim, radius, half = wall_simulation(size, solver_changes={"break_log_capacity": capacity})
    sim.world.throw(ball_for(size, 1.0 if size == "full" else 3.0))
    record = run_frames(sim, frames or (15 if size == "full" else 6))
    out = summarise(record, sim)
    log = sim.world.break_log()
    out.update(break_log_capacity=capacity, log_count=log["count"], log_truncated=log["truncated"],
               log_entries=len(log["bond"]),
               log_modes_valid=all(m in bondlib.MODES for m in log["mode"]))
    return out


def case_nan_injected(size, at_frame=2, frames=None):
    sim, radius, half = wall_simulation(size)
    world = sim.world
    rest = world.model.host["rest_position"]
    free = np.flatnonzero(world.model.host["kinematic"] == 0)
    target = np.asarray([0.0, 1.25 if size == "full" else 0.5, 0.0])
    victim = int(free[np.argmin(np.linalg.norm(rest[free] - target, axis=1))])

    def inject(f):
        if f == at_frame:
            v = world.state.v.to_numpy()
            v[victim] = (np.nan, 0.0, 0.0)
            world.set_state(v=v)
    record = run_frames(sim, frames or (at_frame + 4), before_frame=inject)
    out = summarise(record, sim)
    nonfinite = ~np.isfinite(world.read_state()["v"]).all(1)
    out.update(victim=victim, injected_at_frame=at_frame, detected_at_frame=record.get("error_frame"),
               detected_within_one_frame=record.get("error_frame") == at_frame,
               names_victim=bool(out["named"] == f"element {victim}"),
               elements_nonfinite_when_stopped=int(nonfinite.sum()))
    return out


def case_dt_over_limit(size, factor=1.5, frames=None, breakable=True):
    """Substeps of factor x dt_limit, passed to every step as its dt_max (World refuses such a
    solver.dt with ConfigError). breakable: the wall (its bonds can break); else the stable-dt
    box with unbreakable bonds, gravity and ground off and the small random velocity of
    stable_dt. The guard must stop a run that diverges with a sentence."""
    if breakable:
        sim, radius, half = wall_simulation(size)
        world = sim.world
    else:
        world = World(box_packing(STABLE_BOX, STABLE_SPACING),
                      dataclasses.replace(SCENE.material, **UNBREAKABLE),
                      SolverConfig(gravity=(0.0, 0.0, 0.0), ground=False))
        sim = Simulation(world)
        v0, w0 = perturbation(world.n_elements)
        world.set_state(v=v0, w=w0)
    dt = factor * world.dt_limit
    record = run_frames(sim, frames or (20 if size == "full" else 10), dt_max=dt)
    out = summarise(record, sim)
    e_in = record.get("energy_in", float("nan"))
    speeds = np.linalg.norm(world.read_state()["v"].astype(np.float64), axis=1)
    out.update(dt_factor=factor, dt=dt, dt_limit=world.dt_limit, breakable=breakable,
               detected_at_frame=record.get("error_frame"), element_speed_max=float(np.nanmax(speeds)),
               # frames that ended finite but with energy far above the input: silent divergence
               frames_energy_above_2x_before_stop=int(sum(e > 2.0 * e_in for e in record["energy"])))
    return out


def case_damped_material(size, zeta=0.3, frames=None):
    """The wall's material with bond_damping_ratio zeta at the solver's own dt (dt_max), no
    ball: bonds that break here break from the integrator, not from any load."""
    scene = get_scene("wall")
    material = dataclasses.replace(scene.material, bond_damping_ratio=zeta)
    if size == "full":
        sim = build_simulation(dataclasses.replace(scene, material=material, projectiles=()))
    else:
        packing = box_packing((1.0, 1.0, 0.3), scene.spacing)
        sim = Simulation(World(packing, material, scene.solver, kinematic=scene.anchored(packing.positions),
                               crush=scene.crush), packing=packing)
    record = run_frames(sim, frames or (20 if size == "full" else 10))
    out = summarise(record, sim)
    out.update(bond_damping_ratio=zeta, dt=sim.world.dt_max, dt_limit=sim.world.dt_limit)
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
    sim, radius, half = wall_simulation(size)
    world, dust = sim.world, sim.dust
    aim = SCENE.projectiles[0]
    rng = np.random.default_rng(seed)
    width, height = (WIDTH, HEIGHT) if size == "full" else (1.0, 1.0)
    counts = {"throws": 0, "resets": 0}
    # the energy the scene may hold: the wall at rest plus every ball thrown since the reset
    world.reset()
    first_substep(world)
    rest_energy = mechanical_energy(world)[0]
    budget = {"energy": rest_energy}
    gravity = float(-world.model.gravity.to_numpy()[1])

    def throw():
        x = rng.uniform(-0.4, 0.4) * width
        y = rng.uniform(0.25, 0.85) * height
        ball = Projectile(position=(float(x), float(y), -(half + radius + 0.05)),
                          velocity=aim.velocity, radius=radius, density=aim.density)
        world.throw(ball)
        budget["energy"] += ball.mass * (0.5 * float(np.dot(ball.velocity, ball.velocity)) + gravity * y)
        counts["throws"] += 1

    def reset():
        sim.reset()
        budget["energy"] = rest_energy
        counts["resets"] += 1

    def frame(k):
        if k % reset_every == 0:
            reset()
        if k % throw_every == 0:
            throw()
        return sim.step_frame(FRAME_DT, max_substeps=substeps).substeps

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


# ----------------------------------------------------------------------------- the suite's violent inputs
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
