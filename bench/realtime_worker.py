"""One `bench realtime` measurement, run as a script against a source tree (this one, or a
baseline revision checked out elsewhere), so it imports only what every revision has:
scenes.get_scene, app.window.WindowApp (ti_render.window before it moved) and Shot.step.

    python realtime_worker.py SCENE WIDTH HEIGHT ARCH WARMUP_S FRAMES --out OUT_JSON

(the worker protocol of bench/worker.py, which it cannot import: a baseline tree may predate
it).

The window is shown when a display exists (under Xvfb it costs what a user's window costs),
else it renders headless. The scene first runs at full speed to WARMUP_S simulated seconds
(so the timed frames show the destruction, not the wall at rest), then FRAMES displayed frames
are timed one by one in the window's own loop, with its slow-motion budget.
"""
import json
import os
import statistics
import sys
import time

STARTED = time.perf_counter()


def main(argv):
    if len(argv) != 8 or argv[6] != "--out":
        sys.exit(f"usage: python realtime_worker.py SCENE WIDTH HEIGHT ARCH WARMUP_S FRAMES --out OUT_JSON, not {argv}")
    scene_name, width, height, arch, warmup_s, frames, _, out = argv
    width, height, frames, warmup_s = int(width), int(height), int(frames), float(warmup_s)
    import taichi as ti
    try:  # each tree compiles as its own app does
        from app.backend import init_taichi
        init_taichi(arch, log_level=ti.ERROR)
    except ImportError:  # a baseline revision from before the app package
        ti.init(arch=getattr(ti, arch), log_level=ti.ERROR, offline_cache=True, random_seed=0)
    from scenes import get_scene
    try:
        from app.window import WindowApp
    except ImportError:
        from ti_render.window import WindowApp

    headless = not os.environ.get("DISPLAY")
    app = WindowApp(get_scene(scene_name), res=(width, height), headless=headless)
    app.loop(max_frames=1)
    first_frame_s = time.perf_counter() - STARTED
    shot = app.shot
    while shot.world.time < warmup_s:   # full speed, not drawn
        shot.step()
    app.loop(max_frames=2)  # the budget measures its substep cost; dust renderer compiled
    times, records = [], []
    for _ in range(frames):
        start = time.perf_counter()
        t0 = shot.world.time
        app.loop(max_frames=1)
        times.append(time.perf_counter() - start)
        records.append({"sim_dt": shot.world.time - t0, "substeps": shot.last_substeps,
                        **{k: v for k, v in shot.ms.items()}})
    total = sum(times)
    stage_ms = {k: statistics.median(r[k] for r in records) for k in shot.ms}
    ms = [1e3 * t for t in times]
    result = {"scene": scene_name, "res": f"{width}x{height}", "arch": arch,
              "window": "headless" if headless else "shown",
              "fps": 1e3 / statistics.median(ms),
              "realtime_factor": sum(r["sim_dt"] for r in records) / total,
              "ms_per_frame": statistics.median(ms), "ms_spread": [min(ms), max(ms)],
              "frames": frames, "warmup_s": warmup_s, "first_frame_s": first_frame_s,
              "substeps_per_frame": statistics.median(r["substeps"] for r in records),
              "stage_ms": stage_ms, "t_end": shot.world.time}
    with open(out, "w") as f:
        json.dump(result, f)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
