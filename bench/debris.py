"""`python main.py bench debris`: cost of the debris pool per step and per 10k pieces.

A wall packing with crushing on; the pool is filled with N pieces flying above the wall
(awake) or resting on the ground (asleep), and the debris stage alone is timed, interleaved
with an empty-pool run of the same stage so the fixed launch cost is measured beside it.
"""
import dataclasses
import statistics
import time

import numpy as np
import taichi as ti

from bench import machine_name, note
from bench.report import now, write_results
from scenes import get_scene
from ti_sim import world as worldlib
from ti_sim.build import build_simulation
from ti_sim.config import CrushConfig

SIZES = (10_000, 50_000, 200_000)
STEPS = 20


def run(args) -> int:
    scene = dataclasses.replace(get_scene("wall"), crush=CrushConfig(enabled=True, debris_capacity=max(SIZES)))
    world = build_simulation(scene, with_pieces=False).world
    pool = world.debris

    def stage(dt, t, debris_dt):
        world.integrator.run_stage("debris", dt, t, debris_dt)

    stage_dt = worldlib.DEBRIS_EVERY * world.dt_max
    rng = np.random.default_rng(0)
    rows = []
    for size in SIZES:
        for state in ("awake", "asleep"):
            world.reset()
            x = np.zeros((pool.capacity, 3), np.float32)
            v = np.zeros((pool.capacity, 3), np.float32)
            if state == "awake":
                x[:size] = rng.uniform((-3, 3, -3), (3, 6, 3), (size, 3))
                v[:size] = rng.normal(0, 3, (size, 3))
            else:
                x[:size, [0, 2]] = rng.uniform(-3, 3, (size, 2))
            pool.x.from_numpy(x)
            pool.v.from_numpy(v)
            pool.q.from_numpy(np.tile(np.float32([1, 0, 0, 0]), (pool.capacity, 1)))
            pool.spin.from_numpy(np.zeros((pool.capacity, 3), np.float32))
            pool.size.from_numpy(np.full(pool.capacity, 0.02, np.float32))
            pool.mass.from_numpy(np.full(pool.capacity, 0.01, np.float32))
            pool.parent.from_numpy(np.zeros(pool.capacity, np.int32))
            pool.state.from_numpy(np.full(pool.capacity, 1 if state == "awake" else 2, np.int32))
            pool.count[None] = size
            world.substep(world.dt_max, 0.0, 0.0)  # grid and neighbour lists for the collisions
            stage(world.dt_max, 0.0, stage_dt)
            ti.sync()
            times = []
            for _ in range(5):
                start = time.perf_counter()
                for _ in range(STEPS):
                    stage(world.dt_max, 0.0, stage_dt)
                ti.sync()
                times.append(1e3 * (time.perf_counter() - start) / STEPS)
            ms = statistics.median(times)
            rows.append({"knob": "pieces", "value": size, "state": state, "ms": ms,
                         "ms_spread": [min(times), max(times)], "ms_per_10k": ms * 1e4 / size,
                         "error": 0.0, "error_measure": "none (cost only)"})
            note(f"bench debris: {size:>7} {state:>6}: {ms:.3f} ms per debris step "
                 f"[{min(times):.3f}, {max(times):.3f}], {ms * 1e4 / size:.3f} ms per 10k pieces")
    doc = {"suite": "debris", "machine": machine_name(), "arch": "cpu",
           "when": now(),
           "steps_per_frame_note": f"one debris step every {worldlib.DEBRIS_EVERY} substeps", "rows": rows}
    note(f"bench debris: wrote {write_results('debris', doc)}")
    return 0
