"""`python main.py bench export`: what a shot's exports and cache weigh and cost to write.

The wall (crushing and dust on) simulated for --frames frames (default 90, 3 s), captured
every frame by the Exporter and streamed into a `render --cache` file as the frames come;
then each export format is written --repeats times (default 3). Each row gives the file's size
in MB and the time to write it (median and spread): for the cache, the time each frame
costs (its snapshot, then its write) and the whole file. Results: bench/results/export.json.
"""
import os
import statistics
import tempfile
import time

from bench import ensure_taichi, machine_name, note
from bench.report import fmt, now, print_header, revision, write_results

FRAMES = 90
REPEATS = 3


def run(args) -> int:
    from app.shot import Shot
    from scenes import get_scene
    from ti_render.export import Exporter
    from ti_render.usd import write_usd
    from ti_sim.timeline import CacheWriter
    arch = ensure_taichi()
    frames, repeats = args.frames or FRAMES, min(args.repeats, REPEATS) if args.repeats else REPEATS
    shot = Shot(get_scene("wall"), res=(64, 36))
    exporter = Exporter(shot)
    rows = []
    with tempfile.TemporaryDirectory() as folder:
        cache_path = os.path.join(folder, "wall_cache.npz")
        cache = CacheWriter(cache_path, {"scene_options": {"scene": "wall"}, "seed": 0, "fps": shot.fps})
        snapshot_ms, write_ms = [], []
        for k in range(frames + 1):
            if k:
                shot.step()
                exporter.capture()
            start = time.perf_counter()
            snapshot = shot.snapshot()
            taken = time.perf_counter()
            cache.add(shot.frame_index, snapshot)
            snapshot_ms.append(1e3 * (taken - start))
            write_ms.append(1e3 * (time.perf_counter() - taken))
        start = time.perf_counter()
        cache.close()
        total_s = (sum(snapshot_ms) + sum(write_ms)) / 1e3 + time.perf_counter() - start
        rows.append({"format": "cache (render --cache)", "mb": os.path.getsize(cache_path) / 1e6,
                     "write_ms": total_s * 1e3, "ms_spread": [total_s * 1e3] * 2,
                     "per_frame_snapshot_ms": statistics.median(snapshot_ms),
                     "per_frame_snapshot_spread": [min(snapshot_ms), max(snapshot_ms)],
                     "per_frame_write_ms": statistics.median(write_ms),
                     "per_frame_write_spread": [min(write_ms), max(write_ms)]})
        writers = {"npz (--export)": ("wall.npz", exporter.write_npz),
                   "glb (--export-glb)": ("wall.glb", exporter.write_glb),
                   "usdc (--export-usd)": ("wall.usdc", lambda path: write_usd(path, exporter)),
                   "usda (--export-usd)": ("wall.usda", lambda path: write_usd(path, exporter))}
        for name, (file_name, write) in writers.items():
            path, times = os.path.join(folder, file_name), []
            for _ in range(repeats):
                start = time.perf_counter()
                write(path)
                times.append(1e3 * (time.perf_counter() - start))
            rows.append({"format": name, "mb": os.path.getsize(path) / 1e6, "write_ms": statistics.median(times),
                         "ms_spread": [min(times), max(times)]})
            note(f"bench export: {name}: {rows[-1]['mb']:.1f} MB in {rows[-1]['write_ms'] / 1e3:.2f} s")
    print_header(f"{'format':<22} {'MB':>8} {'write s':>9}  spread s")
    for row in rows:
        print(f"{row['format']:<22} {fmt(row['mb'], '.1f'):>8} {fmt(row['write_ms'] / 1e3, '.2f'):>9}  "
              f"[{row['ms_spread'][0] / 1e3:.2f}, {row['ms_spread'][1] / 1e3:.2f}]")
    c = rows[0]
    lo, hi = c["per_frame_snapshot_spread"]
    print(f"cache per frame: snapshot {c['per_frame_snapshot_ms']:.1f} ms [{lo:.1f}, {hi:.1f}] (the first "
          f"compiles the copies), write {c['per_frame_write_ms']:.1f} ms [{c['per_frame_write_spread'][0]:.1f}, "
          f"{c['per_frame_write_spread'][1]:.1f}]")
    doc = {"suite": "export", "machine": machine_name(), "arch": arch, "when": now(), "revision": revision(),
           "scene": "wall", "frames": frames, "elements": shot.world.n_elements,
           "debris_last_frame": int(exporter.debris_offset[-1] - exporter.debris_offset[-2]), "rows": rows}
    note(f"bench export: wrote {write_results('export', doc)}")
    return 0
