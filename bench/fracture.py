"""Impact fragmentation of a brittle sphere against the published picture.

A sphere of about 3,000 elements of the default material (MaterialConfig()) strikes the
ground at a range of speeds; each run lasts DURATION s after the impact. For each speed:
- the bonds broken, by mode, and whether the sphere rebounds (its centre of mass moving up);
- the fragment masses (connected components of the intact bonds), the largest fragment's
  share of the mass, and the share held by single elements;
- the exponent tau of n(m) ~ m^-tau by discrete maximum likelihood over fragments of
  TAU_RANGE elements (a power law truncated to that range; its standard error from the
  Fisher information), where the fragments are numerous enough to fit.
The fragmentation threshold is the slowest speed at which the largest fragment holds less
than half the mass (Kun & Herrmann, PRE 59, 2623, 1999: below it the sphere is damaged, above
it fragmented). Published 3D impact fragmentation: tau = 2 - 1/D = 1.67 (Astrom et al., PRE
70, 026104, 2004), 1.9-2.6 in experiments (Tillemans & Herrmann, Physica A 217, 261, 1995),
1 to 2.5 in simulations (Sator et al., EPL 81, 44002, 2008), an elastic rebound below the
threshold (Carmona et al., PRE 77, 051302, 2008).
Results: bench/results/fracture.json and fracture.png.
"""
import math
import os

import numpy as np

from bench import ensure_taichi, machine_name, note
from bench.fracture_cases import DURATION, RADIUS, SPACING, SPEEDS, TAU_RANGE, drop, sphere_world, threshold
from bench.report import RESULTS, now, pyplot, save_figure, write_results


def run(args=None):
    arch = ensure_taichi()
    world = sphere_world()
    rows = []
    for speed in SPEEDS:
        row = drop(world, speed)
        rows.append(row)
        note(f"{speed:5.2f} m/s: {row['bonds_broken']:5d} bonds broken, {row['fragments']:4d} fragments, "
             f"largest {row['largest_share']:.2f}, singles {row['single_share']:.2f}, tau {row['tau']:.2f} "
             f"+- {row['tau_error']:.2f}, rebound {row['rebound_ratio']:+.2f}")
    v_c = threshold(rows)
    out = {"suite": "fracture", "arch": arch, "machine": machine_name(), "when": now(),
           "radius": RADIUS, "spacing": SPACING, "elements": world.n_elements, "bonds": world.n_bonds,
           "duration": DURATION, "tau_range": TAU_RANGE, "threshold_speed": v_c, "rows": rows}
    write_results("fracture", out)
    _plot(rows, v_c)
    print(f"sphere of {world.n_elements} elements, {world.n_bonds} bonds; threshold {v_c:g} m/s")
    print(f"{'speed':>6s} {'broken':>7s} {'frags':>6s} {'largest':>8s} {'singles':>8s} {'tau':>12s} {'rebound':>8s}")
    for r in rows:
        print(f"{r['speed']:6.2f} {r['broken_share']:7.3f} {r['fragments']:6d} {r['largest_share']:8.3f} "
              f"{r['single_share']:8.3f} {r['tau']:6.2f}+-{r['tau_error']:4.2f} {r['rebound_ratio']:+8.2f}")
    return out


def _plot(rows, v_c):
    plt = pyplot()
    fig, (left, right) = plt.subplots(1, 2, figsize=(11, 4.2))
    bins = np.unique(np.round(np.logspace(0, math.log10(3000), 18)).astype(int))
    for r in rows:
        sizes = np.asarray(r["fragment_sizes"])
        if len(sizes) < 5:
            continue
        counts, edges = np.histogram(sizes, bins=bins)
        density = counts / np.diff(edges)
        centres = np.sqrt(edges[:-1] * edges[1:])
        keep = density > 0
        left.loglog(centres[keep], density[keep], "o-", ms=3, label=f"{r['speed']:g} m/s (tau {r['tau']:.2f})")
    s = np.array([2.0, 150.0])
    left.loglog(s, 200 * s ** -1.67, "k--", lw=1, label="m^-1.67 (2 - 1/D)")
    left.set_xlabel("fragment mass (elements)")
    left.set_ylabel("fragments per unit mass")
    left.legend(fontsize=7)
    speeds = [r["speed"] for r in rows]
    right.semilogx(speeds, [r["largest_share"] for r in rows], "o-", label="largest fragment")
    right.semilogx(speeds, [r["single_share"] for r in rows], "s-", label="single elements")
    right.semilogx(speeds, [r["broken_share"] for r in rows], "^-", label="bonds broken")
    if math.isfinite(v_c):
        right.axvline(v_c, color="k", ls=":", lw=1, label=f"threshold {v_c:g} m/s")
    right.set_xticks(speeds, [f"{v:g}" for v in speeds])
    right.minorticks_off()
    right.set_xlabel("impact speed (m/s)")
    right.set_ylabel("share of the mass / bonds")
    right.legend(fontsize=8)
    save_figure(fig, os.path.join(RESULTS, "fracture.png"),
                "Impact fragmentation of a brittle sphere (default material)")
