"""`python main.py bench sim`: solver cost per substep versus element count, megakernel
against separate stage kernels and against the reference with no shortcut (REFERENCE_DIVISOR
times smaller substeps, sleeping off), peak memory, and the time to the first frame of `wall`.

The parent process only orchestrates: every configuration runs in a fresh subprocess
(`python -m bench.sim scaling|startup ... --out PATH`, bench/worker.py) so that Taichi state is
clean and peak RSS (`ru_maxrss`) belongs to that configuration alone. Results go to
bench/results/sim.json (the format of bench/report.py) and bench/results/sim.png.

Workload of one size N: the `wall` scene's box (height 2.5 m, thickness 0.3 m) widened until
the jittered packing at the wall's spacing holds about N elements, the wall's material and
solver, elements below the wall's anchor height kinematic, gravity on, and the wall's steel
ball thrown at the centre from just in front of the face. Every timed batch starts from the
same state (World.reset, then the throw) and runs the same number of substeps, so the default
and the separate kernels time the same physics (the same bits): the ball's impact (projectile
and element contacts, bonds breaking); the reference covers the first eighth of that time.
"""
import math
import os
import shutil
import statistics
import sys
import tempfile
import time

from app.backend import resolve_arch
from bench import REFERENCE_DIVISOR, machine_name, note
from bench import worker as workers
from bench.report import RESULTS, now, print_header, pyplot, revision, save_figure, spread, write_results
from bench.worker import peak_rss_mb

SUBSTEPS_PER_BATCH = 50
STARTUP_PAIRS = 3          # cold + warm runs of the wall scene, each pair with fresh caches
REFERENCE_SIZE = 4000      # linearity is cost per element-substep relative to this size
LINEARITY_TARGET = 0.20    # within 20 % per element from 4k to 64k
WORKER_TIMEOUT_S = 3600
BALL_GAP = 0.005           # m between the ball and the wall's face when a batch starts


# ----------------------------------------------------------------------------- helpers


def parse_sizes(text: str) -> list[int]:
    from ti_sim.config import ConfigError  # main.py turns it into one line and exit code 2
    sizes = []
    for part in str(text).split(","):
        part = part.strip()
        try:
            value = int(part)
        except ValueError:
            raise ConfigError(f"--sizes {text!r} is not a comma-separated list of element counts; "
                              "use e.g. 1000,4000,16000.") from None
        if not 10 <= value <= 10_000_000:
            raise ConfigError(f"--sizes: {value} elements is out of range; use 10 to 10,000,000.")
        sizes.append(value)
    return sizes


# ----------------------------------------------------------------------------- workload
def wall_box(size: int, spacing: float):
    """Width of a wall-like box (the wall's height and thickness) holding about `size`
    elements on the packing's grid at `spacing`; (width, height, thickness) in m."""
    from scenes.wall import HEIGHT, THICKNESS
    per_column = (math.floor(HEIGHT / spacing + 1e-6) * math.floor(THICKNESS / spacing + 1e-6))
    columns = max(2, round(size / per_column))
    # half a spacing of slack so the grid's column count is exactly `columns`
    return (columns + 0.5) * spacing, HEIGHT, THICKNESS


def box_mesh(width, height, thickness):
    import trimesh
    box = trimesh.creation.box(extents=(width, height, thickness))
    box.apply_translation((0.0, height / 2, 0.0))
    return box


# ----------------------------------------------------------------------------- workers
def worker_scaling(size: int, arch: str, repeats: int, substeps: int) -> dict:
    import hashlib

    import numpy as np
    import taichi as ti

    from scenes import get_scene
    from ti_sim import world as worldlib
    from ti_sim.build import CACHE_DIR
    from ti_sim.integrator import Integrator
    from ti_sim.config import Projectile
    from ti_sim.packing import pack_mesh

    from app.backend import init_taichi
    arch = init_taichi(arch)
    scene = get_scene("wall")
    width, height, thickness = wall_box(size, scene.spacing)
    started = time.perf_counter()
    packing = pack_mesh(box_mesh(width, height, thickness), scene.spacing, seed=0,
                        with_pieces=False, cache_dir=os.path.join(CACHE_DIR, "packing"))
    packing_s = time.perf_counter() - started
    anchored = scene.anchored(packing.positions)
    started = time.perf_counter()
    world = worldlib.World(packing, scene.material, scene.solver, kinematic=anchored)
    world_s = time.perf_counter() - started
    dt = world.dt_max
    aim = scene.projectiles[0]
    ball = Projectile(position=(0.0, aim.position[1], -(0.5 * thickness + aim.radius + BALL_GAP)),
                      velocity=aim.velocity, radius=aim.radius, density=aim.density)
    # (step, substep, sleep speed): the default, its stages as separate kernels (same bits), and
    # the reference with no shortcut (bench accuracy's: dt / REFERENCE_DIVISOR, sleeping off)
    default_sleep = world.model.parameters.values["sleep_speed"]
    steps = {"megakernel": (world.substep, dt, default_sleep),
             "separate": (world.integrator.substep_separate, dt, default_sleep),
             "reference": (world.substep, dt / REFERENCE_DIVISOR, 0.0)}

    def batch(variant, count):
        step, step_dt, sleep = steps[variant]
        world.model.parameters.set(sleep_speed=sleep)
        world.reset()
        world.throw(ball)
        ti.sync()
        t = 0.0
        cpu = time.process_time()
        start = time.perf_counter()
        for _ in range(count):
            step(step_dt, t, 0.0)
            t += step_dt
        ti.sync()
        elapsed = time.perf_counter() - start
        cpu = time.process_time() - cpu
        u = world.state.u.to_numpy()
        outcome = {"cpu_s": cpu, "fingerprint": hashlib.sha256(u.tobytes() + world.state.bond_state.to_numpy().tobytes()
                                                 + world.state.proj_x.to_numpy().tobytes()).hexdigest(),
                   "bonds_broken": int((world.state.bond_state.to_numpy() != 0).sum()),
                   "ball_speed": float(np.linalg.norm(world.state.proj_v.to_numpy()[0])),
                   "grid_overflow": int(world.grid.overflow[None]),
                   # Verlet-list rebuilds in the batch, where the solver has them
                   "rebuilds": int(world.grid.rebuilds[None]),
                   "finite": bool(np.isfinite(u).all())}
        return elapsed, outcome

    # warm-up: the first launch compiles (or loads from the offline cache), then one full
    # batch each so that caches and the thread pool are hot
    compile_s = {}
    for variant in steps:
        compile_s[variant] = batch(variant, 1)[0]
        batch(variant, substeps)
    times = {v: [] for v in steps}
    outcomes = {v: [] for v in steps}
    load_before = os.getloadavg()[0]
    for r in range(repeats):
        order = list(steps) if r % 2 == 0 else list(steps)[::-1]  # ABBA: drift hits both
        for variant in order:
            elapsed, outcome = batch(variant, substeps)
            times[variant].append(1e3 * elapsed / substeps)
            outcomes[variant].append(outcome)
    reference = outcomes["megakernel"][0]["fingerprint"]
    result = {"requested": size, "elements": world.n_elements, "bonds": world.n_bonds,
              "box_m": [round(width, 4), height, thickness], "anchored": int(anchored.sum()),
              "arch": arch, "dt": dt, "substeps_per_batch": substeps, "batches": repeats,
              "packing_s": packing_s, "world_s": world_s, "peak_rss_mb": peak_rss_mb(),
              "threads": ti.lang.impl.current_cfg().cpu_max_num_threads if arch == "cpu" else None,
              "load_average": [load_before, os.getloadavg()[0]], "variants": {}}
    launches = {"megakernel": 1, "separate": len(Integrator.STAGES), "reference": 1}
    for variant in steps:
        last = outcomes[variant][-1]
        result["variants"][variant] = {
            "ms_per_substep": times[variant], "compile_s": compile_s[variant],
            "cpu_ms_per_substep": [1e3 * o["cpu_s"] / substeps for o in outcomes[variant]],
            "launches_per_substep": launches[variant],
            "bonds_broken_per_batch": last["bonds_broken"], "ball_speed_after": last["ball_speed"],
            "grid_overflow": last["grid_overflow"], "finite": last["finite"],
            "neighbor_rebuilds_per_batch": last["rebuilds"],
            "dt": steps[variant][1], "sleep_speed": steps[variant][2],
            "repeatable": len({o["fingerprint"] for o in outcomes[variant]}) == 1,
            # the reference runs other physics (its own step): no match to ask of it
            "matches_megakernel": (None if variant == "reference" else
                                   all(o["fingerprint"] == reference for o in outcomes[variant]))}
    return result


def worker_startup(arch: str, ti_cache: str) -> dict:
    """Build the real `wall` scene and run one frame; phases in seconds."""
    phases = {}
    t0 = time.perf_counter()
    import taichi as ti
    import ti_sim.build as build
    from scenes import get_scene
    phases["import_s"] = time.perf_counter() - t0
    t = time.perf_counter()
    from app.backend import init_taichi
    arch = init_taichi(arch, offline_cache_file_path=ti_cache)
    phases["ti_init_s"] = time.perf_counter() - t

    # time build_simulation's own steps by wrapping the module functions it calls
    def timed(name, fn):
        def wrapper(*a, **k):
            start = time.perf_counter()
            try:
                return fn(*a, **k)
            finally:
                phases[name] = phases.get(name, 0.0) + time.perf_counter() - start
        return wrapper
    for attr, name in (("build_packing", "packing_s"), ("settle_in_place", "settle_s")):
        if hasattr(build, attr):
            setattr(build, attr, timed(name, getattr(build, attr)))
    scene = get_scene("wall")
    t = time.perf_counter()
    built = build.build_simulation(scene)
    phases["build_simulation_s"] = time.perf_counter() - t
    world = built.world
    t = time.perf_counter()
    substeps = world.advance(1.0 / 30.0)
    ti.sync()
    phases["first_frame_s"] = time.perf_counter() - t
    t = time.perf_counter()
    world.advance(1.0 / 30.0)
    ti.sync()
    phases["second_frame_s"] = time.perf_counter() - t
    phases["to_first_frame_s"] = time.perf_counter() - t0 - phases["second_frame_s"]
    per_substep = phases["second_frame_s"] / substeps
    settle_substeps = world.substeps_for(scene.settle_time)[0] if scene.settle_time > 0 else 0
    return {"arch": arch, "elements": world.n_elements, "bonds": world.n_bonds,
            "substeps_per_frame": substeps, "settle_substeps": settle_substeps,
            "steady_ms_per_substep": 1e3 * per_substep, "peak_rss_mb": peak_rss_mb(), **phases}


def worker_arguments(parser):
    parser.add_argument("mode", choices=("scaling", "startup"))
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--size", type=int, default=4000)
    parser.add_argument("--repeats", type=int, default=5)
    parser.add_argument("--substeps", type=int, default=SUBSTEPS_PER_BATCH)
    parser.add_argument("--ti-cache", default=None)


def measure(a) -> dict:
    if a.mode == "scaling":
        return worker_scaling(a.size, a.arch, a.repeats, a.substeps)
    return worker_startup(a.arch, a.ti_cache)


# ----------------------------------------------------------------------------- parent
def run_worker(args_list, env=None) -> tuple[dict | None, float, str]:
    """One worker subprocess (bench/worker.py); (result or None, wall seconds, error text)."""
    return workers.run(["-m", "bench.sim", *args_list], f"bench sim: {' '.join(args_list[:3])}",
                       env=env, timeout=WORKER_TIMEOUT_S)


def measure_startup(arch: str) -> dict:
    runs = {"cold": [], "warm": []}
    errors = []
    for k in range(STARTUP_PAIRS):
        tmp = tempfile.mkdtemp(prefix="bench-sim-startup-")
        try:
            env = dict(os.environ, TI_DESTRUCTION_CACHE=os.path.join(tmp, "destruction"))
            for kind in ("cold", "warm"):
                result, wall, error = run_worker(
                    ["startup", "--arch", arch, "--ti-cache", os.path.join(tmp, "taichi")], env)
                if result is None:
                    errors.append(f"{kind} run {k + 1}: {error}")
                    note(f"bench sim: startup {kind} run {k + 1} failed: {error}")
                    break
                result["process_wall_s"] = wall
                runs[kind].append(result)
                note(f"bench sim: startup {kind} {k + 1}/{STARTUP_PAIRS}: process {wall:.2f} s, "
                     f"to first frame {result['to_first_frame_s']:.2f} s "
                     f"(packing {result.get('packing_s', 0):.2f}, settle {result.get('settle_s', 0):.2f}, "
                     f"first frame {result['first_frame_s']:.2f})")
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    summary = {"scene": "wall", "runs": runs, "errors": errors,
               "note": "cold: empty packing/settle cache (TI_DESTRUCTION_CACHE) and empty Taichi "
                       "offline cache; warm: the same folders, second run. process_wall_s includes "
                       "interpreter start; to_first_frame_s is from before `import taichi` to the "
                       "end of the first frame. The cold settle compiles the substep kernel and "
                       "runs settle_substeps; compile_estimate_s = that settle minus settle_substeps "
                       "at the steady per-substep cost, plus first minus second frame."}
    for kind, results in runs.items():
        if not results:
            continue
        figures = {}
        for key in ("process_wall_s", "to_first_frame_s", "import_s", "ti_init_s", "packing_s",
                    "settle_s", "build_simulation_s", "first_frame_s", "second_frame_s"):
            values = [r[key] for r in results if key in r]
            if values:
                figures[key] = spread(values)
        precompute = [r.get("packing_s", 0.0) + (r["build_simulation_s"] - r.get("packing_s", 0.0)
                      - r.get("settle_s", 0.0)) for r in results]
        figures["precompute_s"] = spread(precompute)  # packing + World() (host work)
        compile_est = []
        for r in results:
            settle_sim = r["settle_substeps"] * r["steady_ms_per_substep"] / 1e3
            compile_est.append(max(0.0, r.get("settle_s", 0.0) - settle_sim)
                               + max(0.0, r["first_frame_s"] - r["second_frame_s"]))
        figures["compile_estimate_s"] = spread(compile_est)
        summary[kind] = figures
    return summary


def run(args) -> int:
    sizes = parse_sizes(getattr(args, "sizes", "1000,4000,16000,64000"))
    repeats = int(getattr(args, "repeats", None) or 5)
    arch = resolve_arch(getattr(args, "arch", "cpu"))
    when = now()
    configs, failures = [], []
    measured_at = revision()
    for size in sizes:
        note(f"bench sim: {size} elements: packing, compiling, {repeats} x 3 batches of "
             f"{SUBSTEPS_PER_BATCH} substeps ...")
        result, wall, error = run_worker(["scaling", "--arch", arch, "--size", str(size),
                                          "--repeats", str(repeats)])
        if result is None:
            failures.append(f"{size} elements: {error}")
            note(f"bench sim: {size} elements failed: {error}")
            continue
        configs.append(result)
        m = {v: spread(d["ms_per_substep"]) for v, d in result["variants"].items()}
        note(f"bench sim: {result['elements']} elements, {result['bonds']} bonds: " + ", ".join(
             f"{v} {m[v]['median']:.3f} ms [{m[v]['min']:.3f}, {m[v]['max']:.3f}]" for v in m)
             + f" per substep; peak RSS {result['peak_rss_mb']:.0f} MB; {wall:.1f} s")
    note(f"bench sim: time to first frame of `wall`, {STARTUP_PAIRS} cold/warm pairs ...")
    startup = measure_startup(arch)

    rows = make_rows(configs)
    doc = {"suite": "sim", "machine": machine_name(), "arch": configs[0]["arch"] if configs else arch,
           "when": when, "revision": measured_at, "rows": rows, "startup": startup,
           "linearity": linearity_summary(rows), "failures": failures,
           "method": {"substeps_per_batch": SUBSTEPS_PER_BATCH, "batches": repeats,
                      "interleaving": "ABBA per batch pair, same subprocess",
                      "workload": "wall box widened to the size (2.5 m high, 0.3 m thick) at the "
                                  "wall's spacing and material, base below 0.1 m kinematic, gravity, "
                                  "the wall's ball thrown at the centre from 5 mm before the face; "
                                  "every batch starts from World.reset() and the same throw",
                      "peak_rss_mb": "per subprocess, which runs every variant of its size",
                      "reference_size": REFERENCE_SIZE, "linearity_target": LINEARITY_TARGET}}
    path = write_results("sim", doc)
    print_table(doc)
    if rows:
        plot(rows, os.path.join(RESULTS, "sim.png"), doc["machine"])
    note(f"bench sim: wrote {path}" + (" and sim.png" if rows else ""))
    return 0 if not failures and not startup["errors"] else 1


def make_rows(configs) -> list[dict]:
    rows = []
    for c in configs:
        for variant, d in c["variants"].items():
            s = spread(d["ms_per_substep"])
            rows.append({
                "elements": c["elements"], "bonds": c["bonds"], "variant": variant,
                "ms_per_substep": s["median"], "ms_spread": [s["min"], s["max"]],
                "element_substeps_per_s": c["elements"] / (s["median"] / 1e3),
                # what users feel: simulated seconds per wall-clock second at the variant's step
                "sim_s_per_s": d["dt"] / (s["median"] / 1e3),
                "launches_per_substep": d["launches_per_substep"],
                "peak_rss_mb": c["peak_rss_mb"], "requested_elements": c["requested"],
                "box_m": c["box_m"], "dt": d["dt"], "sleep_speed": d["sleep_speed"],
                "ms_per_batch_substep": d["ms_per_substep"],
                "cpu_ms_per_substep": statistics.median(d["cpu_ms_per_substep"]),
                "load_average": c["load_average"],
                "compile_s": d["compile_s"], "packing_s": c["packing_s"], "world_s": c["world_s"],
                "bonds_broken_per_batch": d["bonds_broken_per_batch"],
                "ball_speed_after": d["ball_speed_after"], "grid_overflow": d["grid_overflow"],
                "neighbor_rebuilds_per_batch": d["neighbor_rebuilds_per_batch"],
                "finite": d["finite"], "repeatable": d["repeatable"],
                "matches_megakernel": d["matches_megakernel"], "threads": c["threads"],
                **({"retried_after": c["retried_after"]} if "retried_after" in c else {})})
    # linearity: cost per element-substep relative to the size nearest REFERENCE_SIZE
    for variant in {r["variant"] for r in rows}:
        mine = [r for r in rows if r["variant"] == variant]
        ref = min(mine, key=lambda r: abs(r["requested_elements"] - REFERENCE_SIZE))
        ref_cost = ref["ms_per_substep"] / ref["elements"]
        ref_cpu = ref["cpu_ms_per_substep"] / ref["elements"]
        for r in mine:
            r["per_element_cost_vs_ref"] = (r["ms_per_substep"] / r["elements"]) / ref_cost
            # the same on process CPU time: the work done, whatever share of the cores we got
            r["per_element_cpu_vs_ref"] = (r["cpu_ms_per_substep"] / r["elements"]) / ref_cpu
            r["reference_elements"] = ref["elements"]
    for r in rows:
        if r["variant"] == "separate":
            mega = next((m for m in rows if m["variant"] == "megakernel"
                         and m["elements"] == r["elements"]), None)
            if mega:
                r["vs_megakernel"] = r["ms_per_substep"] / mega["ms_per_substep"]
    return rows


def linearity_summary(rows) -> dict:
    out = {}
    for variant in sorted({r["variant"] for r in rows}):
        mine = sorted((r for r in rows if r["variant"] == variant), key=lambda r: r["elements"])
        above = [r for r in mine if r["elements"] >= mine[0]["reference_elements"]]
        worst = max((r["per_element_cost_vs_ref"] - 1.0 for r in above), key=abs, default=0.0)
        worst_cpu = max((r["per_element_cpu_vs_ref"] - 1.0 for r in above), key=abs, default=0.0)
        out[variant] = {"reference_elements": mine[0]["reference_elements"],
                        "largest_elements": mine[-1]["elements"],
                        "worst_deviation_from_reference": worst,
                        "within_target": abs(worst) <= LINEARITY_TARGET,
                        "worst_cpu_deviation_from_reference": worst_cpu,
                        "cpu_within_target": abs(worst_cpu) <= LINEARITY_TARGET}
    return out


def print_table(doc) -> None:
    rows = sorted(doc["rows"], key=lambda r: (r["elements"], r["variant"]))
    print(f"sim benchmark on {doc['machine']} ({doc['arch']}), {doc['when']}")
    header = (f"{'elements':>8} {'bonds':>7} {'variant':<10} {'ms/substep':>10} {'[min, max]':>17} "
              f"{'elem-substeps/s':>15} {'sim s/s':>7} {'launch':>6} {'per-elem vs ref':>15} {'RSS MB':>7} {'compile s':>9} "
              f"{'CPU ms':>7} {'CPU/elem vs ref':>15} {'load':>5}")
    print_header(header)
    for r in rows:
        lo, hi = r["ms_spread"]
        print(f"{r['elements']:>8} {r['bonds']:>7} {r['variant']:<10} {r['ms_per_substep']:>10.3f} "
              f"{f'[{lo:.3f}, {hi:.3f}]':>17} {r['element_substeps_per_s']:>15.3g} {r['sim_s_per_s']:>7.3f} "
              f"{r['launches_per_substep']:>6} {r['per_element_cost_vs_ref']:>15.2f} "
              f"{r['peak_rss_mb']:>7.0f} {r['compile_s']:>9.2f} {r['cpu_ms_per_substep']:>7.3f} "
              f"{r['per_element_cpu_vs_ref']:>15.2f} "
              f"{max(r['load_average']):>5.1f}")
    print("ms/substep: wall-clock median of the batches, [min, max] over them; sim s/s: simulated "
          "seconds per wall-clock second at the variant's step (1 is real time; the reference steps "
          f"dt / {REFERENCE_DIVISOR} with sleeping off); CPU ms: process CPU "
          "time per substep (all threads); load: 1-minute load average around the timed batches.")
    for variant, s in doc["linearity"].items():
        print(f"linearity ({variant}): worst per-element cost {s['worst_deviation_from_reference']:+.0%} "
              f"wall-clock, {s['worst_cpu_deviation_from_reference']:+.0%} CPU time, "
              f"from {s['reference_elements']} to {s['largest_elements']} elements "
              f"({'within' if s['within_target'] else 'outside'} / "
              f"{'within' if s['cpu_within_target'] else 'outside'} the +-{LINEARITY_TARGET:.0%} target)")
    st = doc["startup"]
    for kind in ("cold", "warm"):
        if kind in st:
            f = st[kind]
            print(f"time to first frame, wall, {kind}: {f['to_first_frame_s']['median']:.2f} s "
                  f"[{f['to_first_frame_s']['min']:.2f}, {f['to_first_frame_s']['max']:.2f}] "
                  f"(process {f['process_wall_s']['median']:.2f} s; import {f['import_s']['median']:.2f}, "
                  f"ti.init {f['ti_init_s']['median']:.2f}, precompute {f['precompute_s']['median']:.2f}, "
                  f"settle {f.get('settle_s', {'median': 0.0})['median']:.2f}, "
                  f"first frame {f['first_frame_s']['median']:.2f} vs steady "
                  f"{f['second_frame_s']['median']:.2f}; compile about "
                  f"{f['compile_estimate_s']['median']:.2f})")
    for failure in doc["failures"] + st["errors"]:
        print(f"failed: {failure}")


def plot(rows, path, machine) -> None:
    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    for variant, marker in (("megakernel", "o"), ("separate", "s"), ("reference", "^")):
        mine = sorted((r for r in rows if r["variant"] == variant), key=lambda r: r["elements"])
        if not mine:
            continue
        n = [r["elements"] for r in mine]
        rate = [r["element_substeps_per_s"] for r in mine]
        rate_err = [[rt - r["elements"] / (r["ms_spread"][1] / 1e3) for r, rt in zip(mine, rate)],
                    [r["elements"] / (r["ms_spread"][0] / 1e3) - rt for r, rt in zip(mine, rate)]]
        left.errorbar(n, rate, yerr=rate_err, marker=marker, capsize=3, label=variant)
        ms = [r["ms_per_substep"] for r in mine]
        ms_err = [[m - r["ms_spread"][0] for r, m in zip(mine, ms)],
                  [r["ms_spread"][1] - m for r, m in zip(mine, ms)]]
        right.errorbar(n, ms, yerr=ms_err, marker=marker, capsize=3, label=variant)
    left.set_xscale("log")
    left.set_xlabel("elements")
    left.set_ylabel("element-substeps per second")
    left.set_title("throughput (median, bars: min-max)")
    right.set_xscale("log")
    right.set_yscale("log")
    right.set_xlabel("elements")
    right.set_ylabel("ms per substep")
    right.set_title("cost per substep")
    for ax in (left, right):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend()
    save_figure(fig, path, f"bench sim: {machine}", dpi=110)


if __name__ == "__main__":
    sys.exit(workers.main(sys.argv[1:], "python -m bench.sim", worker_arguments, measure))
