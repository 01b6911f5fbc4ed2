"""Dust volume renderer: time against error of the brick-hull marcher and the slice baseline.

Workloads on a 64^3 grid over [-2, 2] x [0, 4] x [-2, 2] (open sides): a uniform box of
density 0.6 kg/m^3 and a Gaussian blob (sigma 0.5 m, peak 1.2 kg/m^3); an opaque tilted
plane (view depth from 4 to 10 m across the image) cuts through the dust. At 640x360 and
1280x720 the hull marcher runs at several sample counts (samples per grid diagonal) and the
slice renderer at several slice counts. ms = median of repeats of VolumeRenderer.render
(including the per-frame brick and light passes); rmse / max_error of the display image
against a reference hull march with 16x the samples of the largest count.
Results: bench/results/volume.json and volume.png.
"""
import json
import os
import statistics
import sys
import time
import types

import numpy as np

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "bench", "results")
RESOLUTIONS = ((640, 360), (1280, 720))
HULL_SAMPLES = (16, 32, 64, 128)
SLICE_COUNTS = (16, 32, 64, 128, 256)
REPEATS = 5


def note(message):
    print(message, file=sys.stderr, flush=True)


def ensure_taichi():
    import taichi as ti
    from taichi.lang import impl
    if impl.get_runtime().prog is None:
        ti.init(arch=ti.cpu, log_level=ti.ERROR, offline_cache=True)
    return str(impl.current_cfg().arch).split(".")[-1]


def densities(grid):
    h = grid.h
    axes = [grid.lower[a] + (np.arange(grid.dims[a]) + 0.5) * h for a in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    box = np.where((np.abs(X) < 1.0) & (Y > 0.5) & (Y < 2.5) & (np.abs(Z) < 1.0), 0.6, 0.0)
    r2 = X ** 2 + (Y - 1.5) ** 2 + Z ** 2
    blob = 1.2 * np.exp(-r2 / (2 * 0.5 ** 2))
    return {"box": box.astype(np.float32), "blob": blob.astype(np.float32)}


def run(args=None):
    arch = ensure_taichi()
    import taichi as ti
    from ti_render.camera import Camera
    from ti_render.volume import VolumeRenderer
    from ti_sim.config import DustConfig
    from ti_sim.dust import DustGrid

    grid = DustGrid(DustConfig(enabled=True, resolution=64), (-2, 0, -2), (2, 4, 2))
    cam = Camera(eye=(3.0, 3.5, 6.0), target=(0.0, 1.5, 0.0), fov_y_deg=45.0)
    rows = []
    images = {}
    for res in RESOLUTIONS:
        raster = types.SimpleNamespace(image=ti.Vector.field(3, ti.f32, shape=res),
                                       depth=ti.field(ti.f32, shape=res))
        u = (np.arange(res[0]) + 0.5) / res[0]
        v = (np.arange(res[1]) + 0.5) / res[1]
        depth = (4.0 + 4.0 * u[:, None] + 2.0 * v[None, :]).astype(np.float32)
        background = np.empty(res + (3,), np.float32)
        background[...] = (0.35 + 0.3 * v[None, :, None]) * np.array([0.8, 0.9, 1.0], np.float32)
        raster.depth.from_numpy(depth)
        vols = {m: VolumeRenderer(res, grid, method=m) for m in ("hull", "slices")}
        for name, dens in densities(grid).items():
            grid.density.from_numpy(dens)

            def frame(method, n):
                raster.image.from_numpy(background)
                vols[method].render(cam, raster, samples=n)
                ti.sync()

            frame("hull", 16 * max(HULL_SAMPLES))
            reference = raster.image.to_numpy()
            for method, counts in (("hull", HULL_SAMPLES), ("slices", SLICE_COUNTS)):
                for n in counts:
                    frame(method, n)   # warm-up / compile
                    times = []
                    for _ in range(REPEATS):
                        raster.image.from_numpy(background)
                        t0 = time.perf_counter()
                        vols[method].render(cam, raster, samples=n)
                        ti.sync()
                        times.append((time.perf_counter() - t0) * 1e3)
                    img = raster.image.to_numpy()
                    err = img - reference
                    row = {"workload": name, "method": method, "samples": n,
                           "res": f"{res[0]}x{res[1]}", "ms": statistics.median(times),
                           "rmse": float(np.sqrt(np.mean(err ** 2))),
                           "max_error": float(np.abs(err).max()),
                           "samples_taken": vols[method].counters()["samples_taken"]}
                    rows.append(row)
                    note(f"{name:5s} {method:6s} {n:5d} {row['res']:9s} {row['ms']:9.2f} ms "
                         f"rmse {row['rmse']:.5f} max {row['max_error']:.4f}")
                    if res == RESOLUTIONS[0] and n in (16, 64):
                        images[(name, method, n)] = img
            if res == RESOLUTIONS[0]:
                images[(name, "reference", 16 * max(HULL_SAMPLES))] = reference

    os.makedirs(RESULTS, exist_ok=True)
    out = {"bench": "volume", "arch": arch, "grid": list(grid.dims),
           "error_measure": "display-image RMSE / max abs vs hull march with 16x the largest "
                            "sample count", "rows": rows}
    with open(os.path.join(RESULTS, "volume.json"), "w") as f:
        json.dump(out, f, indent=1)
    _plot(rows, images)
    print(f"{'workload':8s} {'method':7s} {'samples':>7s} {'res':>9s} {'ms':>9s} "
          f"{'rmse':>8s} {'max_err':>8s}")
    for r in rows:
        print(f"{r['workload']:8s} {r['method']:7s} {r['samples']:7d} {r['res']:>9s} "
              f"{r['ms']:9.2f} {r['rmse']:8.5f} {r['max_error']:8.4f}")
    return out


def _plot(rows, images):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig = plt.figure(figsize=(14, 8))
    ax = fig.add_subplot(2, 1, 1)
    for name in ("box", "blob"):
        for method, marker in (("hull", "o"), ("slices", "s")):
            for res, ls in (("640x360", "-"), ("1280x720", "--")):
                sel = [r for r in rows if r["workload"] == name and r["method"] == method
                       and r["res"] == res]
                if sel:
                    ax.loglog([r["ms"] for r in sel], [r["rmse"] for r in sel], marker=marker,
                              linestyle=ls, label=f"{name} {method} {res}")
    ax.set_xlabel("ms / frame")
    ax.set_ylabel("RMSE (display)")
    ax.legend(fontsize=7, ncol=2)
    keys = sorted(images, key=str)
    for i, key in enumerate(keys[:8]):
        a = fig.add_subplot(2, 8, 9 + i)
        a.imshow(np.clip(images[key].transpose(1, 0, 2)[::-1], 0, 1))
        a.set_title(" ".join(str(k) for k in key), fontsize=7)
        a.axis("off")
    fig.tight_layout()
    fig.savefig(os.path.join(RESULTS, "volume.png"), dpi=90)
    plt.close(fig)


if __name__ == "__main__":
    sys.path.insert(0, ROOT)
    run()
