"""Faults: a run killed while it writes leaves no torn output or cache under the real names,
and a corrupt cache file is noticed (one warning line) and computed again."""
import os
import signal
import subprocess
import sys
import time

import numpy as np

from ti_sim.cache import cache_key, cached, written_atomically

from .test_cli import RES_ARG  # test_cli's size: the render kernels compiled there are reused

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def partials(folder):
    return sorted(name for name in os.listdir(folder) if ".partial-" in name)


def test_render_killed_while_writing_leaves_no_torn_video_or_export(tmp_path):
    """SIGKILL while the mp4 is being written (the npz, glb and usd come at the end): none of
    the outputs exists under its name; the next run writes them whole and clears the leftovers."""
    out, npz, glb, usd = tmp_path / "shot.mp4", tmp_path / "shot.npz", tmp_path / "glb", tmp_path / "shot.usdc"
    args = [sys.executable, os.path.join(ROOT, "main.py"), "render", "--scene", "drop", "--res", RES_ARG,
            "--out", str(out), "--export", str(npz), "--export-glb", str(glb) + "/", "--export-usd", str(usd)]
    proc = subprocess.Popen(args + ["--frames", "600"], cwd=ROOT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 600
    while not any(os.path.getsize(tmp_path / name) > 0 for name in partials(tmp_path)):
        assert proc.poll() is None and time.monotonic() < deadline, "the render never started writing"
        time.sleep(0.2)
    time.sleep(1.0)  # frames are flowing into the temporary video
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not out.exists() and not npz.exists() and not (glb / "drop.glb").exists() and not usd.exists(), \
        os.listdir(tmp_path)
    assert partials(tmp_path), "the killed run's temporary video should be what is left"
    done = subprocess.run(args + ["--frames", "2"], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    assert out.stat().st_size > 0 and len(np.load(npz)["time"]) == 2 and (glb / "drop.glb").stat().st_size > 0
    assert usd.read_bytes()[:8] == b"PXR-USDC", "the .usdc should be USD's binary crate format"
    assert partials(tmp_path) == [], "the leftovers of the killed run should be gone"


def test_cache_killed_while_writing_and_corrupt_cache_are_rebuilt(tmp_path, capfd):
    """A process killed inside the write leaves only its temporary; a later read builds the
    arrays again, and a corrupt file under the real name gives one warning and is rebuilt."""
    key = ("faults", 1)
    path = tmp_path / (cache_key(key) + ".npz")
    code = (f"import os, numpy as np; from ti_sim.cache import written_atomically\n"
            f"with written_atomically({str(path)!r}) as temp:\n"
            f"    np.savez(temp, a=np.arange(10 ** 6))\n"
            f"    os._exit(9)\n")
    done = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert done.returncode == 9 and not path.exists() and partials(tmp_path), done.stderr
    arrays = cached(str(tmp_path), key, lambda: {"a": np.arange(3)})
    assert np.array_equal(arrays["a"], np.arange(3)) and path.exists() and partials(tmp_path) == []
    path.write_bytes(b"not an npz file")
    capfd.readouterr()
    arrays = cached(str(tmp_path), key, lambda: {"a": np.arange(4)})
    warning = [line for line in capfd.readouterr().err.splitlines() if line.strip()]
    assert np.array_equal(arrays["a"], np.arange(4)), "a corrupt cache file must be computed again"
    assert len(warning) == 1 and "unreadable" in warning[0] and "computing it again" in warning[0], warning
    assert np.array_equal(cached(str(tmp_path), key, lambda: {"a": np.arange(5)})["a"], np.arange(4))


def test_a_failed_write_leaves_nothing(tmp_path):
    target = tmp_path / "x.json"
    try:
        with written_atomically(str(target)) as temp:
            with open(temp, "w") as f:
                f.write("{half")
            raise RuntimeError("disk full")
    except RuntimeError:
        pass
    assert os.listdir(tmp_path) == []
