"""`python main.py bench realtime`: the interactive window's displayed frame rate and real-time
factor on the default `wall` scene at 640x360, and, with `--baseline REV`, the same measurement
of another git revision interleaved with this tree's (ABAB), for a before/after ratio from one
run. Results: bench/results/realtime.json (the format of bench/report.py: rows with scene,
res, arch, fps, realtime_factor, ms_per_frame, ms_spread) and realtime.png.

Each measurement is a fresh process running bench/realtime_worker.py (the protocol of
bench/worker.py): the window (shown under
a display such as Xvfb, else headless) warms up by simulating the scene at full speed to
WARMUP_S, after the impact, so the timed frames carry the fracture, debris and dust; then
each displayed frame is timed in the window's own loop, with its slow-motion budget.
"""
import json
import os
import shutil
import statistics
import subprocess
import tempfile

from app.backend import resolve_arch
from bench import machine_name, note
from bench import worker as workers
from bench.report import RESULTS, now, pyplot, save_figure, write_results

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
WORKER = os.path.join(ROOT, "bench", "realtime_worker.py")
SCENE, RES = "wall", (640, 360)
WARMUP_S = 0.6
"""Simulated seconds before timing: the ball struck at 0.05 s and the wall is breaking."""
FRAMES = 40
TARGET_FPS = 30.0


def measure(tree: str, arch: str, frames: int) -> dict:
    """One worker run against the source tree `tree`; its result dict."""
    with tempfile.TemporaryDirectory() as tmp:
        script = os.path.join(tmp, "realtime_worker.py")
        shutil.copy(WORKER, script)  # the same measuring code for every tree
        # every tree shares this one's packing cache (same inputs, same packing)
        env = dict(os.environ, PYTHONPATH=tree, TI_LOG_LEVEL="error",
                   TI_DESTRUCTION_CACHE=os.environ.get("TI_DESTRUCTION_CACHE", os.path.join(ROOT, ".cache")))
        result, _, error = workers.run([script, SCENE, str(RES[0]), str(RES[1]), arch, str(WARMUP_S), str(frames)],
                                       f"bench realtime: {tree}", env=env, cwd=tree, tries=1)
        if result is None:
            raise RuntimeError(f"worker failed in {tree}: {error}")
        return result


def baseline_tree(rev: str, tmp: str) -> str:
    """A checkout of `rev` (git worktree) in tmp."""
    path = os.path.join(tmp, "baseline")
    subprocess.run(["git", "-C", ROOT, "worktree", "add", "--detach", "-f", path, rev], check=True,
                   capture_output=True)
    return path


def summarise(runs: list[dict], label: str) -> dict:
    """One row from repeated runs: medians across runs, spread over every timed frame."""
    row = {k: runs[0][k] for k in ("scene", "res", "arch", "window", "frames", "warmup_s")}
    row.update(variant=label, runs=len(runs),
               fps=statistics.median(r["fps"] for r in runs),
               fps_spread=[min(r["fps"] for r in runs), max(r["fps"] for r in runs)],
               realtime_factor=statistics.median(r["realtime_factor"] for r in runs),
               ms_per_frame=statistics.median(r["ms_per_frame"] for r in runs),
               ms_spread=[min(r["ms_spread"][0] for r in runs), max(r["ms_spread"][1] for r in runs)],
               substeps_per_frame=statistics.median(r["substeps_per_frame"] for r in runs),
               first_frame_s=statistics.median(r["first_frame_s"] for r in runs),
               stage_ms={k: statistics.median(r["stage_ms"][k] for r in runs)
                         for k in runs[0]["stage_ms"]})
    return row


def run(args) -> int:
    arch = resolve_arch(getattr(args, "arch", "cpu"))
    repeats = max(1, min(int(getattr(args, "repeats", None) or 5), 5))
    frames = int(getattr(args, "frames", None) or FRAMES)
    rev = getattr(args, "baseline", None)
    if not os.environ.get("DISPLAY"):
        note("bench realtime: no display: the window renders headless (its presentation is not "
             "timed); run under xvfb-run to include it.")
    trees = {"current": ROOT}
    with tempfile.TemporaryDirectory() as tmp:
        if rev:
            trees["baseline"] = baseline_tree(rev, tmp)
        runs = {label: [] for label in trees}
        try:
            for k in range(repeats):
                for label, tree in trees.items():  # interleaved: drift hits both alike
                    note(f"bench realtime: {label} run {k + 1}/{repeats} ({SCENE} {RES[0]}x{RES[1]}, "
                         f"{frames} frames after {WARMUP_S} s) ...")
                    r = measure(tree, arch, frames)
                    runs[label].append(r)
                    note(f"  {r['fps']:.1f} fps, {r['ms_per_frame']:.0f} ms/frame, real-time factor "
                         f"{r['realtime_factor']:.3f}, stages {json.dumps({s: round(v) for s, v in r['stage_ms'].items()})}")
        finally:
            if rev:
                subprocess.run(["git", "-C", ROOT, "worktree", "remove", "--force", trees["baseline"]],
                               capture_output=True)
    rows = [summarise(v, label) for label, v in runs.items()]
    doc = {"suite": "realtime", "machine": machine_name(), "arch": arch,
           "when": now(), "target_fps": TARGET_FPS, "baseline": rev, "rows": rows}
    if rev:
        cur, base = rows[0], rows[1]
        doc["speedup"] = {"ms_per_frame": base["ms_per_frame"] / cur["ms_per_frame"],
                          **{f"{k}_ms": base["stage_ms"][k] / cur["stage_ms"][k]
                             for k in cur["stage_ms"] if cur["stage_ms"][k] > 0 and base["stage_ms"][k] > 0}}
    write_results("realtime", doc)
    print_table(doc)
    plot(doc, os.path.join(RESULTS, "realtime.png"))
    return doc


def print_table(doc):
    print(f"{'variant':9s} {'res':>8s} {'fps':>6s} {'ms/frame':>9s} {'spread':>15s} {'realtime':>9s} "
          f"{'substeps':>8s}  stage ms (median)")
    for r in doc["rows"]:
        stages = "  ".join(f"{k} {v:.1f}" for k, v in r["stage_ms"].items() if v > 0)
        print(f"{r['variant']:9s} {r['res']:>8s} {r['fps']:6.1f} {r['ms_per_frame']:9.1f} "
              f"{r['ms_spread'][0]:6.1f}-{r['ms_spread'][1]:6.1f} {r['realtime_factor']:9.3f} "
              f"{r['substeps_per_frame']:8.0f}  {stages}")
    if "speedup" in doc:
        print("before / after: " + "  ".join(f"{k} {v:.2f}x" for k, v in doc["speedup"].items()))
    met = doc["rows"][0]["fps"] >= doc["target_fps"]
    print(f"target {doc['target_fps']:.0f} fps displayed: {'met' if met else 'not met'} "
          f"({doc['rows'][0]['fps']:.1f} fps)")


def plot(doc, path):
    plt = pyplot()
    rows = doc["rows"]
    stages = [k for k in rows[0]["stage_ms"] if any(r["stage_ms"][k] > 0 for r in rows)]
    fig, ax = plt.subplots(figsize=(7, 3.2))
    for y, r in enumerate(rows):
        left = 0.0
        for k, s in enumerate(stages):
            ax.barh(y, r["stage_ms"][s], left=left, color=f"C{k}", label=s if y == 0 else None)
            left += r["stage_ms"][s]
        ax.text(r["ms_per_frame"], y, f"  {r['fps']:.1f} fps, x{r['realtime_factor']:.3f} real time",
                va="center", fontsize=8)
        ax.plot([r["ms_per_frame"]], [y], "k|", markersize=18)
    ax.axvline(1e3 / doc["target_fps"], color="r", ls="--", lw=1, label=f"{doc['target_fps']:.0f} fps")
    ax.set_yticks(range(len(rows)), [r["variant"] for r in rows])
    ax.set_xlabel("ms per displayed frame (stages: median; bar end: frame median)")
    ax.set_title(f"{rows[0]['scene']} {rows[0]['res']}, {rows[0]['arch']}, window {rows[0]['window']}\n"
                 f"{doc['machine']}", fontsize=9)
    ax.legend(fontsize=7, loc="lower right")
    save_figure(fig, path, dpi=110)
