"""Reruns repeat bit for bit on the CPU with every stage on: crushing, debris, dust and (through
the command line) the spotlight, whatever the thread count and however many frames are asked.

Each frame's fingerprint hashes the whole simulated state (element poses and velocities,
bonds, projectiles, the debris pool, the dust grid's density and velocity, the sorted break
log) and the per-frame figures of --stats. On Vulkan, reruns of the same program on the same
device repeat bit for bit too (test_vulkan_reruns_are_bit_identical); the CPU and Vulkan
backends are not compared bitwise, since their float code differs.
"""
import hashlib
import json
import os
import subprocess
import sys

import numpy as np
import pytest

from .bodies import STRUCK_FRAME
from .test_cli import render_args, run_main, shared_render

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
FRAMES = 6
"""Frames compared: the struck pillar crushes in frame 0 (42,000 debris pieces by frame 5), wall
cracks within them."""


STRUCK = "struck pillar"
"""The scene name fingerprints() takes for tests/bodies.pillar_struck_at_once, in frames of STRUCK_FRAME."""


def fingerprints(scene_name: str, frames: int, arch: str = "cpu", threads: int | None = None):
    """(per-frame hashes of the state and the stats, the last frame's stats as a dict, with
    the object's mass as "total_mass" and whether the solver's loops ran serially as
    "serial_loops") of `scene_name` (or STRUCK), simulated in a fresh process (the thread
    count is fixed when Taichi starts)."""
    frame_dt = STRUCK_FRAME if scene_name == STRUCK else 1.0 / 30.0
    code = f"""
import hashlib, json, sys
import numpy as np
import taichi as ti
from app.backend import init_taichi
init_taichi({arch!r}, log_level=ti.ERROR{f", cpu_max_num_threads={threads}" if threads else ""})
from scenes import get_scene
from tests.bodies import pillar_struck_at_once
from ti_sim.build import build_simulation
from ti_sim.fields import read_fields
scene = pillar_struck_at_once() if {scene_name!r} == {STRUCK!r} else get_scene({scene_name!r})
sim = build_simulation(scene, with_pieces=False)
out = []
for _ in range({frames}):
    sim.step_frame({frame_dt!r})
    h = hashlib.sha256()
    for value in sim.world.read_state().values():
        h.update(np.ascontiguousarray(value).tobytes())
    log = sim.world.break_log()
    for key in ("bond", "time", "position"):
        h.update(np.ascontiguousarray(log[key]).tobytes())
    if sim.debris is not None:
        live = min(int(sim.debris.count[None]), sim.debris.capacity)
        pool = read_fields(sim.debris, names=("x", "v", "q", "size", "mass", "parent", "state"))
        for name in ("x", "v", "q", "size", "mass", "parent", "state"):
            h.update(pool[name][:live].tobytes())
    if sim.dust is not None:
        air = read_fields(sim.dust, names=("density", "velocity"))
        h.update(air["density"].tobytes())
        h.update(air["velocity"].tobytes())
        h.update(json.dumps(sim.dust.mass_balance(), sort_keys=True).encode())
    h.update(repr(sim.world.stats()).encode())
    out.append(h.hexdigest())
import dataclasses
print(json.dumps([out, dict(dataclasses.asdict(sim.world.stats()), total_mass=sim.world.total_mass,
                            serial_loops=sim.world.integrator.serial)]))
"""
    env = {key: value for key, value in os.environ.items() if key != "TI_CPU_MAX_NUM_THREADS"}
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    hashes, last = json.loads(done.stdout.strip().splitlines()[-1])
    return hashes, last


@pytest.mark.parametrize("scene_name", [STRUCK, "wall"])
def test_cpu_reruns_are_bit_identical_across_threads_and_lengths(scene_name):
    """The struck pillar crushes into debris and dust, wall cracks into dust: FRAMES frames on
    one thread (the solver's loops serial) against the first FRAMES of a longer run on two
    threads (parallel), frame by frame (so the thread count, the loops' dispatch and the
    run's length all leave every bit alone)."""
    two, last_two = fingerprints(scene_name, FRAMES + 1, threads=2)
    one, last_one = fingerprints(scene_name, FRAMES, threads=1)
    assert last_one["serial_loops"] and not last_two["serial_loops"], \
        "one thread should run the solver's loops serially and two in parallel (ti_sim/dispatch.py)"
    assert len(set(two)) == FRAMES + 1, "every frame should change the state"
    assert sum(last_one["bonds_broken"].values()) > 0, "the compared frames should have broken bonds"
    if scene_name == STRUCK:
        assert last_one["debris_alive"] > 0 and last_one["mass_dust"] > 0.0, f"the run should crush: {last_one}"
    differ = [k for k in range(FRAMES) if one[k] != two[k]]
    assert not differ, f"{scene_name}: {FRAMES} frames on 1 thread differ from the first {FRAMES} " \
                       f"of {FRAMES + 1} on 2 threads from frame {differ[0]} on"


def test_render_stats_and_export_repeat_with_the_spotlight(tmp_path, tmp_path_factory, worker_id):
    """The spotlight scene (spotlight, dust, haze) through `render --stats --export`: test_cli's
    shared render, on one thread, against the same command on two: the same per-frame figures
    (all but the timings) and the same export."""
    def figures(folder):
        frames = json.loads((folder / "spotlight.json").read_text())["frames"]
        for record in frames:  # all but the timings
            record.pop("ms")
            record.pop("frame_ms")
        export = np.load(folder / "spotlight.npz")
        return frames, {key: hashlib.sha256(export[key].tobytes()).hexdigest() for key in export}

    one_thread = shared_render("spotlight", tmp_path_factory, worker_id)
    done = run_main(*render_args("spotlight", tmp_path), env=dict(os.environ, TI_CPU_MAX_NUM_THREADS="2"),
                    timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    (frames_1, export_1), (frames_2, export_2) = figures(one_thread), figures(tmp_path)
    assert frames_1 == frames_2, "--stats figures differ between 1 and 2 threads"
    assert export_1 == export_2, [key for key in export_1 if export_1[key] != export_2.get(key)]


@pytest.mark.vulkan
def test_vulkan_reruns_are_bit_identical():
    """Two runs of the struck pillar's first two frames on Vulkan (Mesa's lavapipe here, about
    12 s a run): the ball cracks the column and crushes elements into debris and dust, and the
    mass is all accounted for."""
    from .conftest import vulkan_available
    if not vulkan_available():
        pytest.skip("no Vulkan driver on this machine")
    first, last = fingerprints(STRUCK, 2, arch="vulkan")
    assert last["elements_crushed"] > 0 and last["debris_alive"] > 0 and last["mass_dust"] > 0.0, \
        f"the run should crush into debris and dust: {last}"
    ledger = last["mass_elements"] + last["mass_debris"] + last["mass_dust"]
    assert ledger == pytest.approx(last["total_mass"], rel=1e-5), f"{ledger} kg of {last['total_mass']} kg"
    assert first == fingerprints(STRUCK, 2, arch="vulkan")[0], "two Vulkan runs differ"
