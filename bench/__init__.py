"""Benchmarks of the destruction simulator: `python main.py bench NAME`.

Each suite prints a table and writes `bench/results/NAME.json` (and `NAME.png`) in the
format of shared/CONTRACTS.md. Suites run their measurements in fresh subprocesses, so
this module imports nothing heavy.
"""

SUITES = ("sim", "dust", "debris", "volume")


def run_suite(name: str, args) -> int:
    """Run the suite called `name` (main.py's argparse only lets known names through)."""
    if name == "sim":
        from bench import sim
        return sim.run(args)
    if name == "debris":
        from bench import debris
        return debris.run(args)
    if name == "volume":
        from bench import volume
        return volume.run(args)
    if name == "dust":
        from bench import dust
        return dust.run(args)
    raise ValueError(f"unknown benchmark suite {name!r}; known: {', '.join(SUITES)}.")
