"""How a benchmark measurement runs in a fresh process and hands back its result.

A suite (the parent) runs each measurement as `python -m bench.SUITE ARGS... --out PATH` (or
`python SCRIPT ARGS... --out PATH` for a script run against another source tree) with `run`:
Taichi state starts clean, a diverging or crashing case cannot take the others with it, and
peak resident memory (`ru_maxrss`, `peak_rss_mb`) belongs to that one measurement. The worker
side (`main`) parses ARGS, measures, and writes one JSON object to PATH; exit status 0. A
non-zero exit, a missing file or a time-out is a failure, told by the last line of the
worker's stderr; a failed worker is run once more, since Taichi re-reads kernel source when
it compiles, so a source file edited during a run can break that one run.
"""
import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time

from bench import note

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
TIMEOUT_S = 3600


def peak_rss_mb() -> float:
    """Peak resident memory of this process so far, MB (Linux reports KiB)."""
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def main(argv, prog: str, add_arguments, measure) -> int:
    """The worker side: parse argv (`add_arguments(parser)` declares the suite's own; `--out`
    is added here), `measure(args)` -> a JSON-able dict, written to --out."""
    parser = argparse.ArgumentParser(prog=prog)
    add_arguments(parser)
    parser.add_argument("--out", required=True)
    args = parser.parse_args(argv)
    result = measure(args)
    with open(args.out, "w") as f:
        json.dump(result, f, default=float)
    return 0


def run(command, label: str, env=None, cwd: str = ROOT, timeout: float = TIMEOUT_S, tries: int = 2,
        show_stderr: bool = False) -> tuple[dict | None, float, str]:
    """The parent side: run `python COMMAND... --out PATH` (COMMAND e.g. ["-m", "bench.sim",
    "scaling", ...]) up to `tries` times until it succeeds; (result or None, wall seconds of
    the last try, error text). With show_stderr the worker's progress lines reach the
    terminal (a failure then says only its exit code). A retried result carries
    `retried_after`, the first failure."""
    first_error = error = ""
    seconds = 0.0
    for attempt in range(tries):
        result, seconds, error = _run_once(command, env, cwd, timeout, show_stderr)
        if result is not None:
            if attempt:
                result["retried_after"] = first_error
            return result, seconds, ""
        first_error = first_error or error
        note(f"{label}: worker failed ({error})" + ("; retrying once" if attempt + 1 < tries else ""))
    return None, seconds, error


def _run_once(command, env, cwd, timeout, show_stderr) -> tuple[dict | None, float, str]:
    fd, out = tempfile.mkstemp(prefix="bench-worker-", suffix=".json")
    os.close(fd)
    started = time.perf_counter()
    try:
        done = subprocess.run([sys.executable, *command, "--out", out], cwd=cwd, env=env,
                              stdout=subprocess.DEVNULL, stderr=None if show_stderr else subprocess.PIPE,
                              text=True, timeout=timeout)
        seconds = time.perf_counter() - started
        if done.returncode != 0 or os.path.getsize(out) == 0:
            tail = (done.stderr or "").strip().splitlines()[-1:] or [f"exit code {done.returncode}"]
            return None, seconds, f"exit code {done.returncode}: {tail[0][:300]}"
        with open(out) as f:
            return json.load(f), seconds, ""
    except subprocess.TimeoutExpired:
        return None, time.perf_counter() - started, f"timed out after {timeout:g} s"
    finally:
        if os.path.exists(out):
            os.unlink(out)
