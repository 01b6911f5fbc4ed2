"""Benchmarks of the destruction simulator: `python main.py bench NAME`.

Each suite prints a table and writes `bench/results/NAME.json` (and `NAME.png`) in the
format of shared/CONTRACTS.md. Suites run their measurements in fresh subprocesses, so
this module imports nothing heavy.
"""

SUITES = ("sim", "dust", "debris", "volume", "control")


def run_suite(name: str, args) -> int:
    """Run the suite called `name` (main.py's argparse only lets known names through); the
    exit status (suites that return their results dict succeeded)."""
    import importlib
    if name not in SUITES:
        raise ValueError(f"unknown benchmark suite {name!r}; known: {', '.join(SUITES)}.")
    result = importlib.import_module(f"bench.{name}").run(args)
    return result if isinstance(result, int) else 0
