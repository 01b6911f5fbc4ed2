"""Benchmarks of the destruction simulator: `python main.py bench NAME`.

Each suite (bench/NAME.py, imported only when it runs) prints a table and writes
`bench/results/NAME.json` (and `NAME.png`) in the format that bench/report.py describes.
Suites that need a clean process per measurement run it through bench/worker.py. This
module imports nothing heavy.
"""

import os
import sys

REFERENCE_DIVISOR = 8
"""The reference run of bench accuracy and bench sim has no shortcut: the default substep over
this, and sleeping off."""

SUITES = ("sim", "dust", "debris", "volume", "control", "accuracy", "fracture", "realtime", "stress", "scenes", "export", "render")


def run_suite(name: str, args) -> int:
    """Run the suite called `name` (main.py's argparse only lets known names through); the
    exit status (suites that return their results dict succeeded)."""
    import importlib
    if name not in SUITES:
        raise ValueError(f"unknown benchmark suite {name!r}; known: {', '.join(SUITES)}.")
    result = importlib.import_module(f"bench.{name}").run(args)
    return result if isinstance(result, int) else 0


def note(message: str) -> None:
    """Progress for the reader, on stderr (stdout holds the table)."""
    print(message, file=sys.stderr, flush=True)


def ensure_taichi() -> str:
    """Initialise Taichi on the CPU unless the caller (the CLI) already did; the arch name
    as Taichi gives it (x64, cuda, ...)."""
    from app.backend import init_taichi, running_arch
    init_taichi("cpu", keep_running=True)
    return running_arch()


def machine_name() -> str:
    """CPU model and usable cores, for the results' `machine`."""
    import platform
    model = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    try:
        usable = len(os.sched_getaffinity(0))
    except AttributeError:
        usable = os.cpu_count()
    return f"{model}, {usable} cores"
