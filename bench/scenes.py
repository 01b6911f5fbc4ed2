"""`python main.py bench scenes`: what each scene computes, what it costs, and proof that what
it does not use costs nothing. Results: bench/results/scenes.json (a table, no plot).

For every scene, two fresh processes (bench/worker.py: `python -m bench.scenes SCENE profile|time
--out PATH`; one with Taichi's kernel profiler, for the launches; one without, for the
timings) build the Shot at 640x360 and draw FRAMES frames at full speed, the
first ones before anything breaks. It reports
- the stages the scene enables (crushing and debris, dust, spotlight, control map);
- the bytes of Taichi fields each part allocates (a disabled part must hold none);
- the top-level loops compiled into the substep megakernel (crushing adds its own) and which
  kernels ran at all, by stage (a disabled stage must launch none);
- the median ms per frame of each stage, before the first dust and after it;
- the real-time factor: simulated seconds per wall-clock second of the simulation (sim and
  dust) alone and of the whole frame (every stage, the composite included), over the frames
  after the first (which compiles);
- how little inactive regions cost: frames whose dust step was skipped (no dust yet), the
  share of dust bricks that are occupied, of pixels the hull marcher entered, and of debris
  pieces asleep.
"""
import os
import statistics
import sys

from bench import machine_name, note
from bench import worker as workers
from bench.report import now, write_results

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FRAMES = 24
RES = (640, 360)
STAGE_OF_KERNEL = (
    # (kernel name prefix, stage): the first match wins
    ("substep", "sim"), ("_reduce", "sim"), ("_find_nonfinite", "sim"), ("_spawn", "sim"),
    ("update_debris", "raster"), ("update", "raster"), ("_begin_frame", "raster"),
    ("_clear_shadow", "raster"), ("_bin", "raster"), ("_take_deferred", "raster"),
    ("_raster", "raster"), ("_shade", "raster"), ("_resolve", "raster"),
    ("_bricks", "volume"), ("_light", "volume"), ("_march", "volume"), ("_slices", "volume"),
    ("_spot", "volume"), ("_composite", "volume"),
    ("_apply_sources", "dust"), ("_cell_velocity", "dust"), ("_advect", "dust"), ("_curl", "dust"),
    ("_vorticity", "dust"), ("_body_forces", "dust"), ("_dissipate", "dust"), ("_enforce", "dust"),
    ("_compute_divergence", "dust"), ("_rbgs", "dust"), ("_jacobi", "dust"), ("_subtract", "dust"),
    ("_mark_solids", "dust"), ("_clear_solids", "dust"), ("_average_solid", "dust"),
    ("_copy_velocity", "dust"), ("_sum_density", "dust"), ("_residual", "dust"),
    ("_clear", "spotlight"), ("_setup", "spotlight"), ("_spheres", "spotlight"),
    ("snode_", "host reads"), ("tensor_to", "host reads"), ("ext_arr", "host reads"),
)


def field_bytes(obj) -> int:
    """Bytes of the Taichi fields that are attributes of obj."""
    import numpy as np
    import taichi as ti
    from taichi.lang.field import Field
    from taichi.lang.matrix import MatrixField
    total = 0
    for value in vars(obj).values():
        if isinstance(value, Field):
            per = value.n * value.m if isinstance(value, MatrixField) else 1
            size = 8 if value.dtype in (ti.f64, ti.i64) else 4
            total += int(np.prod(value.shape)) * per * size
    return total


def launched_kernels() -> dict:
    """{kernel task name: launches} since the profiler was last cleared."""
    import taichi as ti
    from taichi.profiler.kernel_profiler import get_default_kernel_profiler
    ti.sync()
    profiler = get_default_kernel_profiler()
    profiler._update_records()  # the public API only prints
    counts = {}
    for record in profiler._traced_records:
        counts[record.name] = counts.get(record.name, 0) + 1
    return counts


def stage_of(kernel: str) -> str:
    for prefix, stage in STAGE_OF_KERNEL:
        if kernel.startswith(prefix):
            return stage
    return "other"


def worker(scene_name: str, profile: bool) -> dict:
    """One scene's figures; with `profile`, the kernel launches (the profiler syncs after
    every kernel, so the timings come from a run without it)."""
    import time

    import numpy as np
    import taichi as ti
    from app.backend import init_taichi
    init_taichi("cpu", kernel_profiler=profile)
    from scenes import get_scene
    from app.shot import Shot
    scene = get_scene(scene_name)
    shot = Shot(scene, res=RES)
    w = shot.world
    parts = {"world": w, "debris": getattr(w, "debris", None), "dust": w.dust,
             "raster": shot.raster, "fragments": shot.fragments, "volume": shot.volume,
             "spotlight": shot.spotlight}
    memory = {k: field_bytes(v) if v is not None else 0 for k, v in parts.items()}
    frames, launched = [], {}
    for f in range(FRAMES):
        ti.profiler.clear_kernel_profiler_info()
        start = time.perf_counter()
        shot.step()
        dusty = w.dust is not None and w.dust.has_dust()
        shot.draw()
        shot.display_image()
        record = {"frame": f, "dust": dusty, "ms": dict(shot.ms), "sim_dt": shot.last_sim_dt,
                  "frame_ms": 1e3 * (time.perf_counter() - start)}
        if shot.volume is not None:
            v = shot.volume
            record["bricks_occupied"] = int(v.bricks_nonempty[None]) / int(np.prod(v.nbricks)) if dusty else 0.0
            record["pixels_marched"] = int(v.pixels_marched[None]) / (RES[0] * RES[1]) if dusty else 0.0
        if w.crushing:
            n = min(int(w.debris.count[None]), w.debris.capacity)
            from ti_sim.debris import ASLEEP
            record["debris_alive"] = n
            record["debris_asleep"] = int((w.debris.state.to_numpy()[:n] == ASLEEP).sum())
        record["launches"] = {}
        for name, count in (launched_kernels() if profile else {}).items():
            launched[name] = launched.get(name, 0) + count
            stage = stage_of(name)
            record["launches"][stage] = record["launches"].get(stage, 0) + count
        frames.append(record)
    # the megakernel's top-level loops: offloaded tasks named substep_..._kernel_K
    tasks = sorted({n for n in launched if n.startswith("substep")})
    return {"scene": scene_name, "elements": w.n_elements, "bonds": w.n_bonds,
              "features": {"crushing": bool(w.crushing), "dust": w.dust is not None,
                           "spotlight": shot.spotlight is not None,
                           "control": scene.control.mode != "none"},
              "field_bytes": memory, "substep_tasks": len(tasks), "kernels_launched": launched,
              "frames": frames}


def worker_arguments(parser):
    parser.add_argument("scene")
    parser.add_argument("mode", choices=("profile", "time"))


def summarise(r: dict) -> dict:
    frames = r["frames"]
    stages = ("sim", "dust", "raster", "volume")
    calm = [f for f in frames if not f["dust"]]
    dusty = [f for f in frames if f["dust"]]
    med = lambda rows, k: statistics.median(f["ms"][k] for f in rows) if rows else 0.0  # noqa: E731
    kernels_by_stage = {}
    for name, count in r["kernels_launched"].items():
        kernels_by_stage.setdefault(stage_of(name), set()).add(name.split("_c")[0])
    row = {"scene": r["scene"], "elements": r["elements"], "bonds": r["bonds"],
           "features": r["features"], "field_mb": {k: v / 2 ** 20 for k, v in r["field_bytes"].items()},
           "substep_tasks": r["substep_tasks"],
           "kernels": {k: sorted(v) for k, v in kernels_by_stage.items()},
           "frames_without_dust": len(calm), "frames_with_dust": len(dusty),
           "ms_before_dust": {k: med(calm, k) for k in stages},
           "launches_before_dust": {k: max((f["launches"].get(k, 0) for f in calm), default=0)
                                    for k in ("dust", "volume")},
           "ms_with_dust": {k: med(dusty, k) for k in stages}}
    timed = frames[1:]  # the first frame compiles
    simulated = sum(f["sim_dt"] for f in timed)
    row["realtime_factor_sim"] = simulated / (sum(f["ms"]["sim"] + f["ms"]["dust"] for f in timed) / 1e3)
    row["realtime_factor"] = simulated / (sum(f["frame_ms"] for f in timed) / 1e3)
    if dusty and "bricks_occupied" in dusty[-1]:
        row["bricks_occupied"] = statistics.median(f["bricks_occupied"] for f in dusty)
        row["pixels_marched"] = statistics.median(f["pixels_marched"] for f in dusty)
    if "debris_alive" in frames[-1]:
        row["debris_alive"], row["debris_asleep"] = frames[-1]["debris_alive"], frames[-1]["debris_asleep"]
    return row


def run(args) -> int:
    from scenes import SCENES
    rows, failures = [], []
    for name in SCENES:
        note(f"bench scenes: {name}: {FRAMES} frames at {RES[0]}x{RES[1]} with the kernel profiler ...")
        result = {}
        for mode in ("profile", "time"):
            result[mode], _, _ = workers.run(["-m", "bench.scenes", name, mode], f"bench scenes: {name} {mode}",
                                             env=dict(os.environ, PYTHONPATH=ROOT))
            if result[mode] is None:
                break
        if result.get("time") is None:
            failures.append(name)
            continue
        timed = result["time"]
        for f_timed, f_prof in zip(timed["frames"], result["profile"]["frames"]):
            f_timed["launches"] = f_prof["launches"]
        timed.update(kernels_launched=result["profile"]["kernels_launched"],
                     substep_tasks=result["profile"]["substep_tasks"])
        rows.append(summarise(timed))
    doc = {"suite": "scenes", "machine": machine_name(), "arch": "cpu", "res": f"{RES[0]}x{RES[1]}",
           "when": now(), "frames": FRAMES, "rows": rows, "failures": failures}
    write_results("scenes", doc)
    print_table(doc)
    return doc if not failures else 1


def print_table(doc):
    on = lambda b: "yes" if b else "-"  # noqa: E731
    print(f"{'scene':9s} {'elem':>5s} {'crush':>5s} {'dust':>4s} {'spot':>4s} {'ctrl':>4s} {'tasks':>5s} "
          f"{'debris MB':>9s} {'dust MB':>7s} {'vol MB':>6s} {'spot MB':>7s} | ms before dust: sim dust raster volume"
          f" | ms with dust: sim dust raster volume | bricks pixels asleep | real time: sim, frame")
    for r in doc["rows"]:
        f, mb = r["features"], r["field_mb"]
        b, d = r["ms_before_dust"], r["ms_with_dust"]
        extra = (f"{r.get('bricks_occupied', 0):5.0%} {r.get('pixels_marched', 0):6.0%} "
                 + (f"{r['debris_asleep']}/{r['debris_alive']}" if "debris_alive" in r else "-"))
        print(f"{r['scene']:9s} {r['elements']:5d} {on(f['crushing']):>5s} {on(f['dust']):>4s} "
              f"{on(f['spotlight']):>4s} {on(f['control']):>4s} {r['substep_tasks']:5d} "
              f"{mb['debris']:9.2f} {mb['dust']:7.2f} {mb['volume']:6.2f} {mb['spotlight']:7.2f} | "
              f"{b['sim']:6.0f} {b['dust']:4.0f} {b['raster']:6.0f} {b['volume']:6.0f} ({r['frames_without_dust']} fr) | "
              f"{d['sim']:6.0f} {d['dust']:4.0f} {d['raster']:6.0f} {d['volume']:6.0f} ({r['frames_with_dust']} fr) | {extra}"
              f" | {r['realtime_factor_sim']:.4f} {r['realtime_factor']:.4f}")


if __name__ == "__main__":
    sys.exit(workers.main(sys.argv[1:], "python -m bench.scenes", worker_arguments,
                          lambda a: worker(a.scene, a.mode == "profile")))
