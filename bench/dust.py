"""`python main.py bench dust`: cost of one dust frame (DustGrid.step) against resolution for
each pressure solver at the default iteration count, and the projection residual against the
iteration count at 64^3 (time against error). Results: bench/results/dust.json
(the format of bench/report.py: rows with knob, value, ms, error, error_measure) and dust.png.

Frame workload: a 4 m cube over the ground (open sides and top), a 1 kg/frame dust source at
0.5 m moving at (2, 1, 0) m/s, default DustConfig otherwise; the first frames (compilation)
are not timed. Residual workloads, each from phi = 0: a seeded unit-normal random face
velocity (high-frequency, the checkerboard-heavy case) and a smooth Gaussian jet (low
frequencies, the slow case for relaxation solvers).
"""
import os
import statistics
import time

import numpy as np
import taichi as ti

from bench import ensure_taichi, machine_name, note
from bench.report import RESULTS, now, pyplot, save_figure, write_results
from ti_sim.config import DustConfig
from ti_sim.dust import DustGrid
RESOLUTIONS = (32, 64, 128)
FRAMES = {32: 20, 64: 8, 128: 3}
WARMUP_FRAMES = 2
ITERATIONS = (10, 20, 40, 80, 160)
RESIDUAL_RESOLUTION = 64
SOLVERS = ("jacobi", "rbgs")
LOWER, UPPER = (-2.0, 0.0, -2.0), (2.0, 4.0, 2.0)
DT = 1.0 / 60.0




def source_kernel():

    @ti.kernel
    def puff(grid: ti.template(), mass: ti.f32):
        grid.deposit(ti.Vector([0.0, 0.5, 0.0]), mass, ti.Vector([2.0, 1.0, 0.0]))
    return puff


def time_frames(resolution: int, solver: str, puff) -> dict:
    grid = DustGrid(DustConfig(resolution=resolution, pressure_solver=solver), LOWER, UPPER)
    times = []
    for frame in range(WARMUP_FRAMES + FRAMES[resolution]):
        puff(grid, 1.0)
        ti.sync()
        started = time.perf_counter()
        grid.step(DT)  # reads last_residual: the frame's one sync
        if frame >= WARMUP_FRAMES:
            times.append(1e3 * (time.perf_counter() - started))
    return {"knob": "resolution", "value": resolution, "solver": solver,
            "iterations": grid.config.pressure_iterations, "cells": int(np.prod(grid.dims)),
            "ms": statistics.median(times), "ms_spread": [min(times), max(times)],
            "frames": len(times), "error": grid.last_residual,
            "error_measure": "max|div| after / before projection, last frame",
            "total_mass_kg": grid.total_mass()}


def workload_fields(grid):
    rng = np.random.default_rng(0)
    random = rng.standard_normal(grid.velocity.shape + (3,)).astype(np.float32)
    n = np.array(grid.velocity.shape)
    idx = np.stack(np.meshgrid(*[np.arange(k) for k in n], indexing="ij"), -1).astype(np.float64)
    centre = 0.5 * (n - 1)
    r2 = (((idx - centre) / (0.15 * n)) ** 2).sum(-1)
    jet = np.zeros_like(random)
    jet[..., 0] = np.exp(-0.5 * r2)
    return {"random": random, "jet": jet.astype(np.float32)}


def residual_rows() -> list:
    grid = DustGrid(DustConfig(resolution=RESIDUAL_RESOLUTION), LOWER, UPPER)
    rows = []
    for field_name, field in workload_fields(grid).items():
        for solver in SOLVERS:
            grid.velocity.from_numpy(field)
            grid.project(2, solver, reset_pressure=True)  # compile outside the timing
            for iterations in ITERATIONS:
                grid.velocity.from_numpy(field)
                ti.sync()
                started = time.perf_counter()
                grid.project(iterations, solver, reset_pressure=True)
                ms = 1e3 * (time.perf_counter() - started)
                rows.append({"knob": "pressure_iterations", "value": iterations, "solver": solver,
                             "field": field_name, "resolution": RESIDUAL_RESOLUTION, "ms": ms,
                             "error": grid.last_residual,
                             "error_measure": "max|div| after / before projection, from phi = 0"})
    return rows


def plot(rows, path):
    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    for solver in SOLVERS:
        frame = [r for r in rows if r["knob"] == "resolution" and r["solver"] == solver]
        left.loglog([r["value"] for r in frame], [r["ms"] for r in frame], "o-", label=solver)
        for field, style in (("random", "o-"), ("jet", "s--")):
            sweep = [r for r in rows if r["knob"] == "pressure_iterations"
                     and r["solver"] == solver and r["field"] == field]
            right.loglog([r["ms"] for r in sweep], [max(r["error"], 1e-9) for r in sweep], style,
                         label=f"{solver}, {field}")
            for r in sweep:
                right.annotate(str(r["value"]), (r["ms"], max(r["error"], 1e-9)), fontsize=7)
    left.set(xlabel="resolution (cells on the longest side)", ylabel="ms per frame",
             title="DustGrid.step, default iterations")
    right.set(xlabel="ms per projection", ylabel="max|div| after / before",
              title=f"projection at {RESIDUAL_RESOLUTION}^3 (labels: iterations)")
    for ax in (left, right):
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8)
    save_figure(fig, path, dpi=110)


def run(args=None) -> dict:
    """Run the suite, print the table, write bench/results/dust.json and dust.png. `args` may
    carry `resolutions` (list of ints) to limit the frame sweep."""
    arch = ensure_taichi()
    resolutions = tuple(getattr(args, "resolutions", None) or RESOLUTIONS)
    puff = source_kernel()
    rows = []
    for resolution in resolutions:
        for solver in SOLVERS:
            note(f"dust: frame at {resolution} cells, {solver} ...")
            rows.append(time_frames(resolution, solver, puff))
    note(f"dust: residual sweep at {RESIDUAL_RESOLUTION}^3 ...")
    rows.extend(residual_rows())
    result = {"suite": "dust", "machine": machine_name(), "arch": arch,
              "when": now(), "rows": rows}
    write_results("dust", result)
    plot(rows, os.path.join(RESULTS, "dust.png"))
    print(f"{'knob':<20}{'value':>7}  {'solver':<7}{'field':<8}{'ms':>10}  error")
    for r in rows:
        print(f"{r['knob']:<20}{r['value']:>7}  {r['solver']:<7}{r.get('field', '-'):<8}"
              f"{r['ms']:>10.2f}  {r['error']:.3e}")
    return result


if __name__ == "__main__":
    run(None)
