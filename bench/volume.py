"""Dust volume renderer: time against error of the brick-hull marcher and the slice baseline.

Workloads, each at 640x360 and 1280x720:
* `box` and `blob`, synthetic, on a 64^3 grid over [-2, 2] x [0, 4] x [-2, 2] (open sides):
  a uniform box of density 0.6 kg/m^3 and a Gaussian blob (sigma 0.5 m, peak 1.2 kg/m^3),
  with an opaque tilted plane (view depth from 4 to 10 m across the image) cutting the dust;
* `wall`: the default scene's own dust (its 32^3 grid, its look) WALL_FRAME frames after the
  start, over the scene's rasterized frame and depth buffer.
The hull marcher runs at several sample counts (samples per grid diagonal) and the slice
renderer at several slice counts. ms = median of REPEATS renders (including the per-frame
brick and light passes); rmse / max_error of the display image against a reference hull
march with 16x the samples of the largest count. The summary compares the methods per
workload and resolution: at equal time (each slice count against the best hull setting that
costs no more) the ratio of RMSEs, and at equal RMSE (each slice count against the cheapest
hull setting at least as accurate) the ratio of times.
Also the key-light sweep's stride (VolumeConfig.light_stride) on the blob: ms of the light
pass and the error of the per-cell light transmittance against its closed form.
Results: bench/results/volume.json and volume.png.
"""
import os
import statistics
import time
import types

import numpy as np

from bench import ensure_taichi, machine_name, note
from bench.report import RESULTS, now, pyplot, save_figure, write_results
RESOLUTIONS = ((640, 360), (1280, 720))
HULL_SAMPLES = (16, 32, 64, 128)
SLICE_COUNTS = (16, 32, 64, 128, 256)
REPEATS = 5




def densities(grid):
    h = grid.h
    axes = [grid.lower[a] + (np.arange(grid.dims[a]) + 0.5) * h for a in range(3)]
    X, Y, Z = np.meshgrid(*axes, indexing="ij")
    box = np.where((np.abs(X) < 1.0) & (Y > 0.5) & (Y < 2.5) & (np.abs(Z) < 1.0), 0.6, 0.0)
    r2 = X ** 2 + (Y - 1.5) ** 2 + Z ** 2
    blob = 1.2 * np.exp(-r2 / (2 * 0.5 ** 2))
    return {"box": box.astype(np.float32), "blob": blob.astype(np.float32)}


WALL_FRAME = 45


def synthetic_workloads(ti, grid):
    """(name, density setter, camera, per-resolution (background, depth), light, config)."""
    from ti_render.camera import Camera
    from ti_render.volume import VolumeConfig
    cam = Camera(eye=(3.0, 3.5, 6.0), target=(0.0, 1.5, 0.0), fov_y_deg=45.0)
    frames = {}
    for res in RESOLUTIONS:
        u = (np.arange(res[0]) + 0.5) / res[0]
        v = (np.arange(res[1]) + 0.5) / res[1]
        depth = (4.0 + 4.0 * u[:, None] + 2.0 * v[None, :]).astype(np.float32)
        background = np.empty(res + (3,), np.float32)
        background[...] = (0.35 + 0.3 * v[None, :, None]) * np.array([0.8, 0.9, 1.0], np.float32)
        frames[res] = (background, depth)
    for name, dens in densities(grid).items():
        yield name, grid, dens, cam, frames, (0.45, 0.85, 0.3), VolumeConfig()


def wall_workload():
    """The wall scene's dust and opaque frame WALL_FRAME frames in, at both resolutions."""
    from scenes import get_scene
    from app.shot import Shot, dust_look
    scene = get_scene("wall")
    frames, density = {}, None
    for res in RESOLUTIONS:   # the same seed and backend give the same run at either size
        shot = Shot(scene, res=res)
        for _ in range(WALL_FRAME):
            shot.step()
        shot.draw_opaque()
        frames[res] = (shot.raster.image.to_numpy(), shot.raster.depth.to_numpy())
        density = shot.world.dust.density.to_numpy()
    grid = shot.world.dust
    note(f"wall: dust {grid.total_mass():.3f} kg on {grid.dims} cells at frame {WALL_FRAME}")
    return ("wall", grid, density, shot.camera, frames, scene.lighting.sun_direction,
            dust_look(scene.lighting))


def time_render(ti, vol, raster, background, n):
    times = []
    for _ in range(REPEATS):
        raster.image.from_numpy(background)
        t0 = time.perf_counter()
        vol.render(raster.camera, raster, samples=n, light_dir=raster.light)
        ti.sync()
        times.append((time.perf_counter() - t0) * 1e3)
    return statistics.median(times), raster.image.to_numpy()


def measure(ti, workload, rows, images):
    from ti_render.volume import VolumeRenderer
    name, grid, density, cam, frames, light, config = workload
    grid.density.from_numpy(density)
    for res in RESOLUTIONS:
        background, depth = frames[res]
        raster = types.SimpleNamespace(image=ti.Vector.field(3, ti.f32, shape=res),
                                       depth=ti.field(ti.f32, shape=res), camera=cam, light=light)
        raster.depth.from_numpy(depth)
        vols = {m: VolumeRenderer(res, grid, method=m, config=config) for m in ("hull", "slices")}
        _, reference = time_render(ti, vols["hull"], raster, background, 16 * max(HULL_SAMPLES))
        for method, counts in (("hull", HULL_SAMPLES), ("slices", SLICE_COUNTS)):
            for n in counts:
                time_render(ti, vols[method], raster, background, n)   # warm-up / compile
                ms, img = time_render(ti, vols[method], raster, background, n)
                err = img - reference
                row = {"workload": name, "method": method, "samples": n,
                       "res": f"{res[0]}x{res[1]}", "ms": ms,
                       "rmse": float(np.sqrt(np.mean(err ** 2))),
                       "max_error": float(np.abs(err).max()),
                       "samples_taken": vols[method].counters()["samples_taken"]}
                rows.append(row)
                note(f"{name:5s} {method:6s} {n:5d} {row['res']:9s} {ms:9.2f} ms "
                     f"rmse {row['rmse']:.5f} max {row['max_error']:.4f}")
                if res == RESOLUTIONS[0] and n in (16, 64):
                    images[(name, method, n)] = img
        if res == RESOLUTIONS[0]:
            images[(name, "reference", 16 * max(HULL_SAMPLES))] = reference


def compare(rows):
    """Per workload and resolution: equal-time RMSE ratios and equal-RMSE speedups."""
    out = []
    for name in dict.fromkeys(r["workload"] for r in rows):
        for res in dict.fromkeys(r["res"] for r in rows):
            sel = [r for r in rows if r["workload"] == name and r["res"] == res]
            hull = [r for r in sel if r["method"] == "hull"]
            slices = [r for r in sel if r["method"] == "slices"]
            rmse_ratio, speedup = [], []
            for s in slices:
                cheaper = [h for h in hull if h["ms"] <= s["ms"]]
                if cheaper:
                    rmse_ratio.append(s["rmse"] / max(min(h["rmse"] for h in cheaper), 1e-12))
                better = [h for h in hull if h["rmse"] <= s["rmse"]]
                if better:
                    speedup.append(s["ms"] / min(h["ms"] for h in better))
            out.append({"workload": name, "res": res,
                        "equal_time_rmse_ratio": _spread(rmse_ratio),
                        "equal_rmse_speedup": _spread(speedup)})
    return out


def _spread(values):
    if not values:
        return None
    return {"min": min(values), "median": statistics.median(values), "max": max(values),
            "n": len(values)}


def light_stride_rows(ti, grid):
    """The key-light sweep's stride against the closed-form transmittance of the blob."""
    from scipy.special import erf
    from ti_render.volume import VolumeConfig, VolumeRenderer
    grid.density.from_numpy(densities(grid)["blob"])
    h = grid.h
    axes = [grid.lower[a] + (np.arange(grid.dims[a]) + 0.5) * h for a in range(3)]
    rel = np.stack(np.meshgrid(*axes, indexing="ij"), -1) - np.array([0.0, 1.5, 0.0])
    l = np.array([0.45, 0.85, 0.3]) / np.linalg.norm([0.45, 0.85, 0.3])
    b = rel @ l
    d2 = (rel * rel).sum(-1) - b * b
    tau = 1.2 * np.exp(-d2 / (2 * 0.25)) * 0.5 * np.sqrt(np.pi / 2) * (1 - erf(b / (np.sqrt(2) * 0.5)))
    rows = []
    for stride in (1, 2, 4, 8, 16):
        config = VolumeConfig(light_stride=stride)
        vol = VolumeRenderer((8, 8), grid, config=config)
        vol.key_light.sweep(l)
        ti.sync()
        times = []
        for _ in range(REPEATS):
            t0 = time.perf_counter()
            vol.key_light.sweep(l)
            ti.sync()
            times.append((time.perf_counter() - t0) * 1e3)
        err = np.abs(vol.light_transmittance.to_numpy() - np.exp(-config.extinction * tau))
        rows.append({"knob": "light_stride", "value": stride, "ms": statistics.median(times),
                     "ms_spread": [min(times), max(times)], "error": float(err.max()),
                     "mean_error": float(err.mean()),
                     "error_measure": "max |T_light - closed form| over the cells"})
        note(f"light stride {stride:2d}: {rows[-1]['ms']:7.2f} ms, max error {err.max():.4f}")
    return rows


def run(args=None):
    arch = ensure_taichi()
    import taichi as ti
    from ti_sim.config import DustConfig
    from ti_sim.dust import DustGrid

    grid = DustGrid(DustConfig(enabled=True, resolution=64), (-2, 0, -2), (2, 4, 2))
    rows, images = [], {}
    for workload in synthetic_workloads(ti, grid):
        measure(ti, workload, rows, images)
    measure(ti, wall_workload(), rows, images)
    summary = compare(rows)
    light_rows = light_stride_rows(ti, grid)

    out = {"suite": "volume", "bench": "volume", "arch": arch, "grid": list(grid.dims),
           "machine": machine_name(),
           "when": now(),
           "error_measure": "display-image RMSE / max abs vs hull march with 16x the largest "
                            "sample count", "rows": rows, "comparison": summary,
           "light_rows": light_rows}
    write_results("volume", out)
    _plot(rows, images)
    print(f"{'workload':8s} {'method':7s} {'samples':>7s} {'res':>9s} {'ms':>9s} "
          f"{'rmse':>8s} {'max_err':>8s}")
    for r in rows:
        print(f"{r['workload']:8s} {r['method']:7s} {r['samples']:7d} {r['res']:>9s} "
              f"{r['ms']:9.2f} {r['rmse']:8.5f} {r['max_error']:8.4f}")
    print("\nhull against slices (min / median / max over the slice counts; target >= 4)")
    print(f"{'workload':8s} {'res':>9s} {'equal-time RMSE ratio':>26s} {'equal-RMSE speedup':>26s}")
    for c in summary:
        cells = [" / ".join(f"{c[k][q]:.1f}" for q in ("min", "median", "max")) if c[k] else "-"
                 for k in ("equal_time_rmse_ratio", "equal_rmse_speedup")]
        print(f"{c['workload']:8s} {c['res']:>9s} {cells[0]:>26s} {cells[1]:>26s}")
    print("\nkey-light sweep stride (blob, 64^3): ms, max error of T_light")
    for r in light_rows:
        print(f"  stride {r['value']:2d}  {r['ms']:7.2f} ms  {r['error']:.4f}")
    return out


def _plot(rows, images):
    plt = pyplot()
    fig = plt.figure(figsize=(14, 8))
    ax = fig.add_subplot(2, 1, 1)
    for name in ("box", "blob", "wall"):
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
    keys = sorted((k for k in images if k[2] != 64), key=str)
    for i, key in enumerate(keys[:12]):
        a = fig.add_subplot(4, 6, 13 + i)
        a.imshow(np.clip(images[key].transpose(1, 0, 2)[::-1], 0, 1))
        a.set_title(" ".join(str(k) for k in key), fontsize=7)
        a.axis("off")
    save_figure(fig, os.path.join(RESULTS, "volume.png"), dpi=90)


if __name__ == "__main__":
    run()
