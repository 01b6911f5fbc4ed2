"""What every benchmark suite writes, and the helpers its tables and plots share.

Results format. `python main.py bench NAME` writes `bench/results/NAME.json` (`write_results`)
and, where the suite plots, `bench/results/NAME.png` (`save_figure`). The JSON is one object:

    {"suite": "NAME", "machine": "CPU model, N cores", "arch": "cpu", "when": "ISO-8601",
     "rows": [{...one measured configuration...}, ...], ...}

plus what the suite adds at the top level (`revision`, `failures`, `method`, `seconds`, its
own summaries). The rows:
- `sim`: `elements`, `bonds`, `variant` ("megakernel" or "separate"), `ms_per_substep`
  (median), `ms_spread` ([min, max]), `element_substeps_per_s`, `launches_per_substep`;
- `volume`: `workload`, `method` ("hull" or "slices"), `samples` (or slices), `res`, `ms`,
  `rmse`, `max_error`;
- `control`: `scene`, `control` ("hierarchy" or "flat"), `speed` (m/s), `hard_broken_share`
  (broken share of the bonds inside regions the map marks hard), `hard_regions_intact`
  (fraction of hard regions that end in one fragment), `fragments`, `median_fragment_elements`;
- `realtime`: `scene`, `res`, `arch`, `fps` (displayed frames per second after warm-up,
  median), `realtime_factor` (simulated seconds per wall-clock second), `ms_per_frame`,
  `ms_spread`;
- `scenes`: one row a scene: the stages it enables, the bytes of fields each part allocates,
  the kernels launched by stage and the median ms per frame of each stage;
- `export`: `format`, `mb` (the file's size), `write_ms` with `ms_spread`, and for the
  cache the per-frame `per_frame_snapshot_ms` and `per_frame_write_ms` with their spreads;
- `accuracy`, `dust`, `debris`, `stress`: rows as the suite defines them, each with `knob`,
  `value`, `ms` and `error`, plus `error_measure` naming what the error is (`default: true`
  on a knob's configured default where the suite sweeps one).
Times are milliseconds of wall clock (`ms`, `ms_per_*`), spreads `[min, max]`.
"""
import datetime
import json
import math
import os
import statistics
import subprocess

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "bench", "results")


def now() -> str:
    """The local time, ISO-8601 with its offset, for the results' `when`."""
    return datetime.datetime.now(datetime.timezone.utc).astimezone().isoformat(timespec="seconds")


def revision() -> str:
    """The git commit the solver was measured at, with '+dirty' when ti_sim/ has edits."""
    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True,
                              text=True, timeout=10).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "ti_sim"], cwd=ROOT,
                               capture_output=True, text=True, timeout=10).stdout.strip()
        return head + ("+dirty" if dirty else "") if head else "unknown"
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def spread(values) -> dict:
    """Median, min and max (NaN when there are no values)."""
    values = list(values)
    if not values:
        return {"median": float("nan"), "min": float("nan"), "max": float("nan")}
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def fmt(x, spec: str = ".3g") -> str:
    """A table cell: '-' for a missing or non-finite value."""
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return format(x, spec)


def print_header(header: str) -> None:
    """A table's header line, underlined."""
    print(header)
    print("-" * len(header))


def write_results(name: str, doc: dict, default=None) -> str:
    """Write `doc` to bench/results/NAME.json; its path. `default` converts what json cannot."""
    os.makedirs(RESULTS, exist_ok=True)
    path = os.path.join(RESULTS, f"{name}.json")
    with open(path, "w") as f:
        json.dump(doc, f, indent=1, default=default)
    return path


def pyplot():
    """matplotlib.pyplot on the file-only Agg backend (no display needed)."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def save_figure(fig, path: str, title: str | None = None, dpi: int = 100, title_size: int = 9) -> None:
    """Title (optional), lay out, write `path`, and free the figure."""
    import matplotlib.pyplot as plt
    if title:
        fig.suptitle(title, fontsize=title_size)
    fig.tight_layout()
    os.makedirs(os.path.dirname(path), exist_ok=True)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
