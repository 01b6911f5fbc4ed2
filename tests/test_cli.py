"""End-to-end tests of the command line: `python main.py ...` in a subprocess.

Every run uses the CPU backend unless it tests backend selection, small images (160x90) and
few frames. Packings and settled states come from the repository's default cache (.cache),
so only the first run on a fresh checkout pays for building them.
"""
import fcntl
import json
import math
import os
import shutil
import subprocess
import sys
import time

import imageio.v2 as imageio
import numpy as np
import pytest

from scenes import SCENES

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
MAIN = os.path.join(ROOT, "main.py")
RES = (160, 90)
RES_ARG = f"{RES[0]}x{RES[1]}"
MODES = ("tension", "shear", "bending", "twist", "crush")
STAGES = ("sim", "dust", "raster", "volume", "composite", "timeline")
FRAME_KEYS = ("frame", "t", "substeps", "elements_alive", "bonds_intact", "bonds_broken",
              "kinetic_energy", "elastic_energy", "ms", "frame_ms")


def run_main(*args, cwd=ROOT, env=None, timeout=300):
    """Run main.py with this interpreter; returns the CompletedProcess (text mode)."""
    environment = dict(os.environ if env is None else env)
    environment.setdefault("PYTHONUNBUFFERED", "1")
    return subprocess.run([sys.executable, MAIN, *map(str, args)], cwd=cwd, env=environment,
                          capture_output=True, text=True, timeout=timeout)


def stderr_lines(done):
    """Non-empty stderr lines, without Taichi's banner lines."""
    return [line for line in done.stderr.splitlines()
            if line.strip() and not line.startswith("[Taichi]")]


def describe(done):
    return f"exit {done.returncode}\n--- stdout\n{done.stdout[-2000:]}\n--- stderr\n{done.stderr[-3000:]}"


def read_video(path):
    """All frames of an mp4 or gif as uint8 arrays."""
    with imageio.get_reader(str(path)) as reader:
        return [np.asarray(frame) for frame in reader]


def assert_image_size(frame, res=RES, what="frame"):
    assert frame.shape[:2] == (res[1], res[0]), \
        f"{what} is {frame.shape[1]}x{frame.shape[0]}, expected {res[0]}x{res[1]}"


def assert_not_blank(frame, what="frame"):
    rgb = np.asarray(frame)[..., :3].astype(np.float64)
    assert rgb.std() > 2.0, f"{what} is (nearly) one flat colour: std {rgb.std():.2f}"


# ---------------------------------------------------------------------------- scenes
def test_scenes_lists_every_scene_without_reading_a_mesh():
    """One line per scene with its summary; from the second start on (the first may measure
    ring.toml's mesh for the cache), no module of trimesh is imported (scenes/__init__.py)."""
    run_main("scenes", timeout=60)
    done = run_main("scenes", env=dict(os.environ, PYTHONPROFILEIMPORTTIME="1"), timeout=60)
    assert done.returncode == 0, describe(done)
    assert " trimesh" not in done.stderr, "listing the scenes imported trimesh"
    lines = [line for line in done.stdout.splitlines() if line.strip() and not line.startswith("[Taichi]")]
    assert len(lines) == len(SCENES), f"expected one line per scene ({len(SCENES)}), got:\n{done.stdout}"
    for name, scene in SCENES.items():
        matching = [line for line in lines if name in line.split()]
        assert len(matching) == 1, f"scene {name!r} should be on exactly one line:\n{done.stdout}"
        assert scene.summary in matching[0], f"line for {name!r} lacks its summary: {matching[0]!r}"


# ---------------------------------------------------------------------------- render, per scene
RENDERED_SCENES = ("wall", "spotlight", "statue", "ring")
"""One scene per feature set: crushing and dust, the spotlight in a hazy room, a brittleness
map, a scene file. `drop` (no features) runs in the window tests and `pillar` (crushing and
dust, like `wall`) in test_export and test_crushing."""


def render_args(name, folder):
    """The command line of a shared render of scene `name` into `folder`: 3 frames with --stats,
    the wall's also with --cache, the spotlight's with --export (test_determinism reruns it)."""
    extra = {"wall": ["--cache", folder / f"{name}_cache.npz"], "spotlight": ["--export", folder / f"{name}.npz"]}
    return ["render", "--scene", name, "--frames", 3, "--res", RES_ARG, "--out", folder / f"{name}.mp4",
            "--stats", folder / f"{name}.json", *extra.get(name, [])]


def shared_render(name, tmp_path_factory, worker_id):
    """render_args(name) on one Taichi thread, made once per test run: the first worker to ask
    renders it, holding a lock the other waits on, and both then read the files."""
    base = tmp_path_factory.getbasetemp()
    shared = base if worker_id == "master" else base.parent  # the run's folder, above the workers'
    folder = shared / f"render_{name}"
    with open(shared / f"render_{name}.lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        if not (folder / "done").exists():
            folder.mkdir(exist_ok=True)
            done = run_main(*render_args(name, folder), env=dict(os.environ, TI_CPU_MAX_NUM_THREADS="1"))
            assert done.returncode == 0, describe(done)
            (folder / "done").touch()
    return folder


@pytest.fixture(scope="module", params=RENDERED_SCENES)
def rendered(request, tmp_path_factory, worker_id):
    """One shared render per scene (shared_render), for the tests below."""
    name = request.param
    folder = shared_render(name, tmp_path_factory, worker_id)
    return {"name": name, "out": folder / f"{name}.mp4", "stats": folder / f"{name}.json",
            "cache": folder / f"{name}_cache.npz" if name == "wall" else None}


def test_render_writes_mp4(rendered):
    out = rendered["out"]
    assert out.is_file() and out.stat().st_size > 0, f"{out} missing or empty"
    frames = read_video(out)
    assert len(frames) == 3, f"{out} holds {len(frames)} frames, expected 3"
    for k, frame in enumerate(frames):
        assert_image_size(frame, what=f"{out.name} frame {k}")
    assert_not_blank(frames[-1], f"{out.name} last frame")


def is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def test_render_stats_follow_the_contract(rendered):
    doc = json.loads(rendered["stats"].read_text())
    for key in ("scene", "arch", "seed", "res", "fps", "config", "frames"):
        assert key in doc, f"stats lack top-level key {key!r}: {sorted(doc)}"
    assert doc["scene"] == rendered["name"]
    assert doc["arch"] == "cpu"
    assert doc["seed"] == 0
    assert doc["res"] == list(RES)
    assert doc["fps"] == 30
    config = doc["config"]
    assert isinstance(config, dict) and config, "config must be the resolved configuration"
    for key in ("elements", "bonds"):
        assert isinstance(config.get(key), int) and config[key] > 0, f"config[{key!r}] = {config.get(key)!r}"

    frames = doc["frames"]
    assert len(frames) == 3, f"{len(frames)} frame records for 3 frames"
    for k, rec in enumerate(frames):
        for key in FRAME_KEYS:
            assert key in rec, f"frame {k} lacks {key!r}: {sorted(rec)}"
        assert rec["frame"] == k
        assert isinstance(rec["substeps"], int) and rec["substeps"] >= 1, rec["substeps"]
        assert set(rec["bonds_broken"]) == set(MODES), f"bonds_broken modes {sorted(rec['bonds_broken'])}"
        assert all(isinstance(v, int) and v >= 0 for v in rec["bonds_broken"].values()), rec["bonds_broken"]
        assert set(STAGES) <= set(rec["ms"]), f"ms lacks stages: {sorted(rec['ms'])}"
        assert all(is_number(v) and v >= 0 for v in rec["ms"].values()), rec["ms"]
        for key in ("t", "kinetic_energy", "elastic_energy"):
            assert is_number(rec[key]), f"frame {k} {key} = {rec[key]!r} is not a finite JSON number"
        assert rec["kinetic_energy"] >= 0 and rec["elastic_energy"] >= 0, rec
        # t is the simulated time at the end of the frame
        assert abs(rec["t"] - (k + 1) / doc["fps"]) < 1e-9, f"frame {k}: t = {rec['t']!r}, expected {(k + 1) / 30}"
        assert 0 < rec["elements_alive"] <= config["elements"]
        broken = sum(rec["bonds_broken"].values())
        assert rec["bonds_intact"] + broken == config["bonds"], \
            f"frame {k}: {rec['bonds_intact']} intact + {broken} broken != {config['bonds']} bonds"
    # breaks only accumulate
    for before, after in zip(frames, frames[1:]):
        for mode in MODES:
            assert after["bonds_broken"][mode] >= before["bonds_broken"][mode]
    # every stage that ran was timed, one that did not reads 0, and they share out the frame
    for rec in frames:
        ms = rec["ms"]
        assert ms["sim"] > 0 and ms["raster"] > 0 and ms["composite"] > 0, ms
        if rec.get("dust_grid_mass", 0.0) == 0.0:
            assert ms["dust"] == 0 and ms["volume"] == 0, f"no dust yet, yet dust stages timed: {ms}"
        assert (ms["timeline"] > 0) == (rendered["cache"] is not None), f"--cache timed wrongly: {ms}"
        total = sum(ms.values())
        assert 0.9 * rec["frame_ms"] <= total <= rec["frame_ms"] + 1e-3, \
            f"stages sum to {total:.3f} ms of a {rec['frame_ms']:.3f} ms frame: {ms}"


@pytest.mark.parametrize("rendered", ["wall"], indirect=True)
def test_replay_of_the_cache_shows_the_rendered_frames_without_simulating(rendered, tmp_path):
    """`run --replay` of the wall's `render --cache` (crushing and dust on), in the headless
    window: it plays the recorded frames in order (at most one a displayed frame at 1x), each
    with the rendered frame's figures, all but the timings, and no substep simulated; the
    scene comes from the cache."""
    stats, shot = tmp_path / "replay.json", tmp_path / "replay.png"
    done = run_main("run", "--replay", rendered["cache"], "--headless", "--frames", 8, "--res", RES_ARG,
                    "--stats", stats, "--screenshot", shot, cwd=tmp_path)
    assert done.returncode == 0, describe(done)
    doc = json.loads(stats.read_text())
    assert doc["scene"] == "wall"
    rendered_frames = {r["frame"]: r for r in json.loads(rendered["stats"].read_text())["frames"]}
    shown = [r["frame"] for r in doc["frames"]]
    assert shown == sorted(shown) and shown[0] == 0 and len(set(shown)) >= 2, f"frames played: {shown}"
    assert all(b - a <= 1 for a, b in zip(shown, shown[1:])), f"a frame was skipped at 1x: {shown}"
    for replay in doc["frames"]:
        original = rendered_frames[replay["frame"]]
        assert replay["substeps"] == 0 and replay["ms"]["sim"] == 0, replay
        for key in set(original) - {"ms", "frame_ms", "substeps"}:
            assert replay[key] == original[key], (replay["frame"], key, replay[key], original[key])
    assert_not_blank(imageio.imread(shot), "replay screenshot")


# ---------------------------------------------------------------------------- other outputs
def test_render_gif(tmp_path):
    out = tmp_path / "clip.gif"
    done = run_main("render", "--scene", "drop", "--frames", 2, "--res", RES_ARG, "--out", out)
    assert done.returncode == 0, describe(done)
    frames = read_video(out)
    assert len(frames) == 2, f"gif holds {len(frames)} frames, expected 2"
    for k, frame in enumerate(frames):
        assert_image_size(frame, what=f"gif frame {k}")
    assert_not_blank(frames[0], "gif frame 0")


def test_render_png_folder(tmp_path):
    folder = tmp_path / "frames"
    done = run_main("render", "--scene", "wall", "--frames", 2, "--res", RES_ARG, "--out", f"{folder}/")
    assert done.returncode == 0, describe(done)
    names = sorted(os.listdir(folder))
    assert len(names) == 2 and all(n.endswith(".png") for n in names), f"folder holds {names}"
    for n in names:
        image = imageio.imread(folder / n)
        assert_image_size(image, what=n)
        assert_not_blank(image, n)


# ---------------------------------------------------------------------------- window (GGUI)
def test_run_headless_screenshot(tmp_path):
    shot = tmp_path / "shot.png"
    done = run_main("run", "--headless", "--frames", 2, "--screenshot", shot, "--res", RES_ARG, cwd=tmp_path)
    assert done.returncode == 0, describe(done)
    assert shot.is_file(), f"no screenshot written\n{describe(done)}"
    image = imageio.imread(shot)
    assert_image_size(image, what="headless screenshot")
    assert_not_blank(image, "headless screenshot")
    assert not (tmp_path / "out").exists(), "headless run fell back to writing a video"


def free_display():
    # each parallel test worker (gw0, gw1, ...) looks in its own range: no two race for one
    worker = int(os.environ.get("PYTEST_XDIST_WORKER", "gw0").lstrip("gw") or 0)
    first = 90 + 20 * worker
    for n in range(first, first + 20):
        if not os.path.exists(f"/tmp/.X11-unix/X{n}") and not os.path.exists(f"/tmp/.X{n}-lock"):
            return n
    pytest.skip("no free X display number")


@pytest.fixture(scope="module")
def xvfb():
    """A private Xvfb server; yields its DISPLAY string."""
    if shutil.which("Xvfb") is None:
        pytest.skip("Xvfb is not installed")
    n = free_display()
    proc = subprocess.Popen(["Xvfb", f":{n}", "-screen", "0", "640x480x24", "-nolisten", "tcp"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    socket = f"/tmp/.X11-unix/X{n}"
    deadline = time.monotonic() + 10
    while not os.path.exists(socket):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            pytest.skip(f"Xvfb :{n} did not start")
        time.sleep(0.05)
    yield f":{n}"
    proc.terminate()
    try:
        proc.wait(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()


def test_run_window_under_xvfb(xvfb, tmp_path):
    shot = tmp_path / "window.png"
    env = dict(os.environ, DISPLAY=xvfb)
    env.pop("WAYLAND_DISPLAY", None)
    done = run_main("run", "--frames", 2, "--screenshot", shot, "--res", RES_ARG, cwd=tmp_path, env=env)
    assert done.returncode == 0, describe(done)
    assert not (tmp_path / "out").exists(), f"the window did not open, it fell back to a video\n{describe(done)}"
    assert shot.is_file(), f"no screenshot written\n{describe(done)}"
    image = imageio.imread(shot)
    assert_image_size(image, what="window screenshot")
    assert_not_blank(image, "window screenshot")


def screenshot_frame(path):
    """The frame index a window screenshot's name ends with (scene_stamp_frame.png)."""
    return int(path.stem.rsplit("_", 1)[1])


def wait_for_screenshot(folder, accept, press=None, timeout=180):
    """The frame index of the first screenshot under `folder` that `accept`s it, waiting for
    the window to write one (calling `press` each second to ask for another)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if press is not None:
            press()
        time.sleep(1)
        found = [screenshot_frame(p) for p in folder.glob("*.png")]
        if any(accept(index) for index in found):
            return max(found)
    raise AssertionError(f"the window wrote no screenshot in {timeout} s")


def test_window_input_under_xvfb(xvfb, tmp_path):
    """The real window driven by X events (xdotool): a click throws a ball, Space pauses and
    the simulation holds, Left three times goes back three recorded frames, P writes a
    screenshot, Space resumes from the frame shown, R resets to t = 0 with no projectiles,
    Esc quits; run --stats records the frames and the events."""
    if shutil.which("xdotool") is None:
        pytest.skip("xdotool is not installed")
    env = dict(os.environ, DISPLAY=xvfb)
    env.pop("WAYLAND_DISPLAY", None)
    stats = tmp_path / "window.json"
    proc = subprocess.Popen([sys.executable, str(MAIN), "run", "--scene", "drop", "--res", RES_ARG,
                             "--stats", str(stats)], cwd=tmp_path, env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)

    def xdo(*args):
        return subprocess.run(["xdotool", *map(str, args)], env=env, capture_output=True,
                              text=True, timeout=60)

    try:
        ready = False
        for line in proc.stderr:          # the window says so after its first frame
            if "window open" in line:
                ready = True
                break
        assert ready, f"the window never opened (exit {proc.poll()})"
        window = xdo("search", "--name", "destruction").stdout.split()[0]
        width, height = (int(v) for v in RES_ARG.split("x"))
        time.sleep(3)
        xdo("mousemove", "--window", window, width // 2, height // 2)
        xdo("click", "--window", window, 1)
        time.sleep(3)
        xdo("key", "--window", window, "space")
        time.sleep(3)
        for _ in range(3):
            xdo("key", "--window", window, "Left")
            time.sleep(0.5)
        # A slow frame (the first scrub compiles the copy kernels) takes every key pressed
        # meanwhile in one batch; the screenshots' frame numbers show how far the window got.
        xdo("key", "--window", window, "p")
        shown = wait_for_screenshot(tmp_path / "out", lambda index: True)
        xdo("key", "--window", window, "space")
        wait_for_screenshot(tmp_path / "out", lambda index: index > shown,
                            press=lambda: xdo("key", "--window", window, "p"))
        xdo("key", "--window", window, "r")
        time.sleep(3)
        xdo("key", "--window", window, "Escape")
        proc.wait(timeout=120)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, proc.stderr.read()
    doc = json.loads(stats.read_text())
    events = [e["event"].split()[0] for e in doc["events"]]
    assert events[:7] == ["throw", "pause", "scrub", "scrub", "scrub", "screenshot", "resume"], doc["events"]
    assert events[-1] == "reset" and set(events[7:-1]) == {"screenshot"}, doc["events"]
    frames = doc["frames"]
    by_event = {e["event"].split()[0]: e["frame"] for e in doc["events"]}
    thrown = [f for f in frames if f["projectiles_thrown"] > 0]
    assert thrown, "no ball was thrown"
    paused = [i for i, f in enumerate(frames) if f["paused"]]
    times = [frames[i]["t"] for i in paused]
    assert len(paused) >= 2 and paused == list(range(paused[0], paused[-1] + 1)), "pausing did not hold"
    assert all(b <= a for a, b in zip(times, times[1:])), f"the simulation ran while paused: {times}"
    # the events give the frame shown after each scrub (the keys may arrive in one frame)
    pause_index = by_event["pause"]
    scrubbed = [int(e["event"].split()[1]) for e in doc["events"] if e["event"].startswith("scrub")]
    assert scrubbed == [pause_index - 1, pause_index - 2, pause_index - 3], (pause_index, scrubbed)
    live = {f["frame"]: f["t"] for f in frames[:paused[0]]}
    resumed = frames[paused[-1] + 1]   # its record numbers frames from 0: frame index - 1
    assert resumed["frame"] == scrubbed[-1] and resumed["t"] > live[scrubbed[-1] - 1], \
        f"resuming should go on from frame {scrubbed[-1]} (t = {live[scrubbed[-1] - 1]}): {resumed}"
    after_reset = frames[[i for i, f in enumerate(frames) if f["projectiles_thrown"] > 0][-1] + 1]
    assert after_reset["t"] < 0.05 and after_reset["projectiles_thrown"] == 0, after_reset
    assert sum(after_reset["bonds_broken"].values()) == 0
    assert by_event["pause"] >= by_event["throw"]
    shots = sorted((tmp_path / "out").glob("drop_*.png"), key=screenshot_frame)
    assert len(shots) == events.count("screenshot"), shots
    image = imageio.imread(shots[0])
    assert_image_size(image, what="P screenshot")
    assert_not_blank(image, "P screenshot")


def test_run_without_display_renders_video(tmp_path):
    env = dict(os.environ)
    env.pop("DISPLAY", None)
    env.pop("WAYLAND_DISPLAY", None)
    done = run_main("run", "--frames", 2, "--res", RES_ARG, cwd=tmp_path, env=env)
    assert done.returncode == 0, describe(done)
    said = [line for line in stderr_lines(done) if "display" in line.lower()]
    assert len(said) == 1, f"expected one line saying there is no display, got {said}\n{describe(done)}"
    assert "no display" in said[0].lower(), said[0]
    out = tmp_path / "out" / "wall.mp4"
    assert out.is_file(), f"{out} not written\n{describe(done)}"
    frames = read_video(out)
    assert len(frames) == 2, f"{out} holds {len(frames)} frames, expected 2"
    assert_image_size(frames[0], what="fallback video frame")


# ---------------------------------------------------------------------------- backends
def test_default_backend_fits_the_machine_and_says_why(tmp_path):
    """Without --arch (and without DESTRUCTION_ARCH) the render takes the backend that the
    drivers' own answer calls for (app.backend.gpu_plan of app.gpu_probe), and says which and
    why in one line; on a machine whose only Vulkan device is a software renderer (lavapipe
    here) that is the CPU."""
    from app.backend import ARCH_ENV, gpu_plan, probe_gpus
    out, stats = tmp_path / "auto.mp4", tmp_path / "auto.json"
    env = {k: v for k, v in os.environ.items() if k != ARCH_ENV}
    done = run_main("render", "--scene", "drop", "--frames", 1, "--res", RES_ARG, "--out", out,
                    "--stats", stats, timeout=400, env=env)
    assert done.returncode == 0, describe(done)
    said = [line for line in stderr_lines(done) if line.startswith("backend: ")]
    assert len(said) == 1, f"expected one 'backend: ...' line\n{describe(done)}"
    gpus = probe_gpus()
    expected = gpu_plan(gpus)[0][0]
    arch = json.loads(stats.read_text())["arch"]
    assert arch == expected and said[0].startswith(f"backend: {expected} ("), (arch, said, gpus)
    if not gpus["cuda"] and gpus["vulkan"] and all(kind == "cpu" for _, kind in gpus["vulkan"]):
        assert arch == "cpu" and "software" in said[0], said
    assert len(read_video(out)) == 1


def test_backend_plan_prefers_cuda_then_a_hardware_vulkan_gpu_and_never_a_software_one():
    from app.backend import gpu_plan
    lavapipe, nvidia = ("llvmpipe (LLVM 15.0.6, 256 bits)", "cpu"), ("NVIDIA RTX A6000", "discrete")
    assert gpu_plan({"cuda": ["NVIDIA H100"], "vulkan": [nvidia]})[0] == ["cuda", "vulkan", "cpu"]
    assert gpu_plan({"cuda": ["NVIDIA H100"], "vulkan": []})[0] == ["cuda", "cpu"]
    assert gpu_plan({"cuda": [], "vulkan": [lavapipe, ("Intel(R) Iris Xe", "integrated")]})[0] == ["vulkan", "cpu"]
    plan, why = gpu_plan({"cuda": [], "vulkan": [lavapipe]})
    assert plan == ["cpu"] and "software" in why and "llvmpipe" in why, why
    assert gpu_plan({"cuda": [], "vulkan": []})[0] == ["cpu"]


def test_gpu_probe_names_this_machines_vulkan_devices_by_kind():
    """The probe asks the Vulkan loader itself: every device it lists has one of Vulkan's
    device types, and Mesa's llvmpipe, where present, is a software (cpu) device."""
    from app.backend import probe_gpus
    from app.gpu_probe import VULKAN_KINDS
    from tests.conftest import vulkan_available
    gpus = probe_gpus()
    assert all(kind in VULKAN_KINDS for _, kind in gpus["vulkan"]), gpus
    assert all(kind == "cpu" for name, kind in gpus["vulkan"] if "llvmpipe" in name), gpus
    assert bool(gpus["vulkan"]) == vulkan_available(), gpus


# ---------------------------------------------------------------------------- bad input
def _bad_inputs():
    out = "{tmp}/x.mp4"
    return [
        pytest.param(["render", "--scene", "no_such_scene", "--frames", "1", "--out", out], id="unknown-scene"),
        pytest.param(["run", "--scene", "no_such_scene", "--frames", "1"], id="run-unknown-scene"),
        pytest.param(["render", "--res", "0x10", "--frames", "1", "--out", out], id="res-0x10"),
        pytest.param(["render", "--res", "abc", "--frames", "1", "--out", out], id="res-abc"),
        pytest.param(["run", "--res", "abc", "--frames", "1"], id="run-res-abc"),
        pytest.param(["render", "--frames", "1", "--out", "/proc/forbidden/x.mp4"], id="out-under-proc"),
        pytest.param(["render", "--frames", "1", "--out", "{tmp}/a_file/x.mp4"], id="out-under-a-file"),
        pytest.param(["render", "--frames", "1", "--out", "{tmp}/readonly/x.mp4"], id="out-read-only-dir"),
        pytest.param(["render", "--frames", "1", "--out", "{tmp}/a_dir.mp4"], id="out-is-a-folder"),
        pytest.param(["render", "--frames", "1", "--out", "{tmp}/x.avi"], id="out-avi"),
        pytest.param(["render", "--frames", "1", "--out", out, "--stats", "{tmp}/missing/dir/s.json"],
                     id="stats-folder-missing"),
        pytest.param(["run", "--headless", "--frames", "1", "--screenshot", "{tmp}/x.bmp"], id="screenshot-bmp"),
        pytest.param(["render", "--frames", "0", "--out", out], id="frames-0"),
        pytest.param(["render", "--frames", "-3", "--out", out], id="frames-neg"),
        pytest.param(["run", "--frames", "0"], id="run-frames-0"),
        pytest.param(["render", "--frames", "1", "--fps", "0", "--out", out], id="fps-0"),
        pytest.param(["render", "--frames", "1"], id="render-without-out"),
        pytest.param(["render", "--arch", "cuda", "--frames", "1", "--res", RES_ARG, "--out", out], id="arch-cuda"),
        pytest.param(["render", "--arch", "metal", "--frames", "1", "--out", out], id="arch-unknown"),
        pytest.param(["render", "--seed", "-1", "--frames", "1", "--out", out], id="seed-neg"),
        pytest.param(["render", "--dt", "-1e-4", "--frames", "1", "--out", out], id="dt-neg"),
        pytest.param(["render", "--dt", "abc", "--frames", "1", "--out", out], id="dt-abc"),
        pytest.param(["render", "--dt", "1", "--frames", "1", "--res", RES_ARG, "--out", out],
                     id="dt-above-stable-limit"),
        pytest.param(["no_such_command"], id="unknown-command"),
        pytest.param(["render", "--mesh", "{tmp}/none.obj", "--frames", "1", "--out", out], id="mesh-missing"),
        pytest.param(["render", "--mesh", "{tmp}/junk.obj", "--frames", "1", "--out", out], id="mesh-not-a-mesh"),
        pytest.param(["render", "--mesh", "{tmp}/open.stl", "--frames", "1", "--out", out], id="mesh-not-watertight"),
        pytest.param(["render", "--mesh", "{tmp}/torus.obj", "--elements", "10", "--frames", "1", "--out", out],
                     id="mesh-too-few-elements"),
        pytest.param(["render", "--map", "{tmp}/none.png", "--frames", "1", "--res", RES_ARG, "--out", out],
                     id="map-missing"),
        pytest.param(["render", "--map", "{tmp}/junk.obj", "--frames", "1", "--res", RES_ARG, "--out", out],
                     id="map-not-an-image"),
        pytest.param(["render", "--frames", "1", "--out", out, "--export", "{tmp}/x.txt"], id="export-not-npz"),
        pytest.param(["render", "--frames", "1", "--out", out, "--export-usd", "{tmp}/x.obj"], id="export-usd-not-usd"),
        pytest.param(["render", "--frames", "1", "--out", out, "--cache", "{tmp}/x.zip"], id="cache-not-npz"),
        pytest.param(["run", "--replay", "{tmp}/a_file", "--headless", "--frames", "1"], id="replay-not-a-cache"),
        pytest.param(["run", "--replay", "{tmp}/missing.npz", "--headless", "--frames", "1"], id="replay-missing"),
        pytest.param(["render", "--frames", "1", "--out", out, "--export", "{tmp}/missing/x.npz"],
                     id="export-folder-missing"),
        pytest.param(["render", "--scene", "{tmp}/unknown_key.toml", "--frames", "1", "--out", out],
                     id="toml-unknown-key"),
        pytest.param(["render", "--scene", "{tmp}/wrong_type.toml", "--frames", "1", "--out", out],
                     id="toml-wrong-type"),
        pytest.param(["render", "--scene", "{tmp}/not_toml.toml", "--frames", "1", "--out", out],
                     id="toml-syntax"),
        pytest.param(["render", "--scene", "{tmp}/no_mesh.toml", "--frames", "1", "--out", out],
                     id="toml-no-mesh"),
        pytest.param(["render", "--scene", "{tmp}/bad_step_bound.toml", "--frames", "1", "--out", out],
                     id="toml-bad-step-bound"),
    ]


BAD_SCENE_FILES = {
    "unknown_key.toml": ('[mesh]\nfile = "torus.obj"\n[material]\nyoungs = 5e7\n', "material.youngs"),
    "wrong_type.toml": ('[mesh]\nfile = "torus.obj"\nelements = "many"\n', "mesh.elements"),
    "not_toml.toml": ("[mesh\nfile = torus.obj\n", "not valid TOML"),
    "no_mesh.toml": ('name = "x"\n[material]\ndensity = 2000.0\n', "[mesh]"),
    "bad_step_bound.toml": ('[mesh]\nfile = "torus.obj"\n[solver]\nstep_bound = "eigen"\n', "solver.step_bound"),
}


def write_user_assets(folder):
    """A torus and a half-red, half-blue map (the asset path's inputs), an open box, junk."""
    import imageio.v3 as iio
    import trimesh
    trimesh.creation.torus(major_radius=1.0, minor_radius=0.35).export(folder / "torus.obj")
    box = trimesh.creation.box()
    trimesh.Trimesh(box.vertices, box.faces[:-2], process=False).export(folder / "open.stl")
    (folder / "junk.obj").write_text("this is not a mesh")
    image = np.zeros((32, 32, 3), np.uint8)
    image[:, :16] = (220, 30, 30)
    image[:, 16:] = (30, 30, 220)
    iio.imwrite(folder / "map.png", image)
    for name, (text, _) in BAD_SCENE_FILES.items():
        (folder / name).write_text(text)


@pytest.mark.parametrize("args", _bad_inputs())
def test_bad_input_is_one_sentence_and_exit_2(args, tmp_path, request):
    (tmp_path / "a_file").write_text("not a folder")
    (tmp_path / "a_dir.mp4").mkdir()
    write_user_assets(tmp_path)
    readonly = tmp_path / "readonly"
    readonly.mkdir()
    readonly.chmod(0o555)
    if request.node.callspec.id == "out-read-only-dir" and os.access(readonly, os.W_OK):
        pytest.skip("running as a user who may write into read-only folders (root)")
    if "cuda" in args and shutil.which("nvidia-smi") is not None:
        pytest.skip("this machine may have CUDA")
    argv = [a.replace("{tmp}", str(tmp_path)) for a in args]
    try:
        done = run_main(*argv, cwd=tmp_path, timeout=120)
    finally:
        readonly.chmod(0o755)
    lines = stderr_lines(done)
    assert done.returncode == 2, describe(done)
    assert "Traceback" not in done.stderr and "Traceback" not in done.stdout, describe(done)
    assert len(lines) == 1, f"stderr should be exactly one line, got {len(lines)}\n{describe(done)}"
    assert lines[0].startswith("error: ") and len(lines[0]) > len("error: ") + 10, lines[0]
    assert not (tmp_path / "x.mp4").exists() and not (tmp_path / "x.avi").exists(), "an output was written"


def test_non_watertight_mesh_is_a_config_error():
    import trimesh

    from scenes.base import Scene
    from ti_sim.build import build_packing
    from ti_sim.config import ConfigError

    def open_box():
        box = trimesh.creation.box(extents=(1.0, 0.5, 0.5))
        box.apply_translation((0.0, 0.5, 0.0))
        return trimesh.Trimesh(vertices=box.vertices, faces=box.faces[:-2], process=False)

    scene = Scene(name="open_box", summary="a box missing one side", mesh=open_box, spacing=0.1)
    with pytest.raises(ConfigError) as caught:
        build_packing(scene)
    message = str(caught.value)
    assert "watertight" in message, message
    assert "open_box" in message, f"the error does not name the scene: {message}"
    assert "\n" not in message, f"not one sentence: {message!r}"


def test_own_mesh_and_map_in_one_command(tmp_path):
    """`render --mesh torus.obj --map map.png`: read, scaled, packed to about the asked
    element count and rendered, with the scene named after the file."""
    write_user_assets(tmp_path)
    out, stats = tmp_path / "torus.mp4", tmp_path / "torus.json"
    done = run_main("render", "--mesh", tmp_path / "torus.obj", "--map", tmp_path / "map.png",
                    "--elements", "400", "--frames", "3", "--res", RES_ARG, "--out", out,
                    "--stats", stats)
    assert done.returncode == 0, describe(done)
    assert len(read_video(out)) == 3
    doc = json.loads(stats.read_text())
    assert doc["scene"] == "torus"
    assert 250 <= doc["config"]["elements"] <= 600, doc["config"]["elements"]


def test_scene_files_name_the_bad_key(tmp_path):
    """Each malformed scene file gives one sentence naming the file and what is wrong."""
    from scenes.files import load_scene_file
    from ti_sim.config import ConfigError
    write_user_assets(tmp_path)
    for name, (_, expected) in BAD_SCENE_FILES.items():
        with pytest.raises(ConfigError) as caught:
            load_scene_file(str(tmp_path / name))
        message = str(caught.value)
        assert expected in message and name in message and "\n" not in message, message
    # a good one: the built-in ring file, by path
    from scenes import SCENES, get_scene
    ring = get_scene(os.path.join(ROOT, "scenes", "ring.toml"))
    assert ring.name == "ring" and "ring" in SCENES
    assert ring.projectiles[0].velocity == (0.0, 0.0, 12.0)
    assert ring.material.tensile_strain_limit == 5.0e-3
