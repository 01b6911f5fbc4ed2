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
import time

import numpy as np
import trimesh

from bench import ensure_taichi, machine_name, note
from bench.report import RESULTS, now, pyplot, save_figure, write_results
from ti_sim import bonds as bondlib
from ti_sim.cache import CACHE_DIR
from ti_sim.config import MaterialConfig, SolverConfig
from ti_sim.control import fragments
from ti_sim.packing import pack_mesh
from ti_sim.world import World

RADIUS = 0.1
"""Sphere radius, m: a laboratory sample, small enough that its weight strains it 30 times
less than the slowest impact (at 0.5 m its own weight crushes the soft default material)."""
SPACING = 0.0112
"""Grid step of the packing, m: about 3,000 elements in the sphere."""
SPEEDS = (0.25, 0.5, 1.0, 2.0, 2.5, 3.0, 4.0, 6.0, 8.0)
"""Impact speeds, m/s."""
DURATION = 0.03
"""Seconds simulated from the impact: the stress waves cross the sphere (2R / sqrt(E / rho)
= 1.4 ms) about 20 times."""
TAU_RANGE = (2, 150)
"""Fragment sizes (elements) the exponent is fitted over."""
MIN_FRAGMENTS_FOR_TAU = 20


def sphere_world(material=None, seed=0) -> World:
    """The sphere, resting 1 mm above the ground (cached packing)."""
    mesh = trimesh.creation.icosphere(subdivisions=3, radius=RADIUS)
    mesh.apply_translation((0.0, RADIUS + 1e-3, 0.0))
    packing = pack_mesh(mesh, SPACING, seed=seed, with_pieces=False, cache_dir=os.path.join(CACHE_DIR, "packing"))
    return World(packing, material or MaterialConfig(), SolverConfig())


def tau_fit(sizes, lo=TAU_RANGE[0], hi=TAU_RANGE[1]):
    """(tau, standard error, fragments used) of P(s) ~ s^-tau on the integers [lo, hi] by
    maximum likelihood (Clauset, Shalizi & Newman, SIAM Rev. 51, 661, 2009, discrete case,
    truncated); (nan, nan, n) with fewer than MIN_FRAGMENTS_FOR_TAU fragments in range."""
    s = np.asarray(sizes, np.float64)
    s = s[(s >= lo) & (s <= hi)]
    if len(s) < MIN_FRAGMENTS_FOR_TAU:
        return math.nan, math.nan, len(s)
    support = np.arange(lo, hi + 1, dtype=np.float64)
    logs = np.log(support)
    mean_log = float(np.log(s).mean())
    taus = np.linspace(0.2, 6.0, 2901)
    weights = np.exp(-np.outer(taus, logs))
    z = weights.sum(1)
    loglik = -taus * mean_log - np.log(z)
    k = int(np.argmax(loglik))
    p = weights[k] / z[k]
    variance = float((p * logs ** 2).sum() - (p * logs).sum() ** 2)  # Fisher information per fragment
    return float(taus[k]), 1.0 / math.sqrt(len(s) * variance), len(s)


def drop(world, speed, duration=DURATION) -> dict:
    """Reset, strike the ground at `speed` m/s, run `duration` s; the row of measures."""
    world.reset()
    n = world.n_elements
    world.set_state(v=np.tile(np.array([[0.0, -speed, 0.0]], np.float32), (n, 1)))
    started = time.perf_counter()
    world.advance(duration)
    st = world.read_state()
    elapsed = time.perf_counter() - started
    mass = world.model.mass.to_numpy().astype(np.float64)
    intact = st["bond_state"] == bondlib.INTACT
    labels = fragments(n, world.model.packing.bonds, intact)
    frag_mass = np.bincount(labels, weights=mass)
    frag_count = np.bincount(labels)
    total = mass.sum()
    stats = world.stats()
    tau, tau_err, fitted = tau_fit(frag_count)
    com_vy = float((mass * st["v"][:, 1]).sum() / total)
    return {"speed": speed, "elements": n, "bonds_broken": int((~intact).sum()),
            "broken_share": float((~intact).mean()),
            "bonds_broken_by_mode": {k: int(v) for k, v in stats.bonds_broken.items()},
            "fragments": int(len(frag_count)), "largest_share": float(frag_mass.max() / total),
            "single_share": float(frag_mass[frag_count == 1].sum() / total),
            "tau": tau, "tau_error": tau_err, "tau_fragments": fitted,
            "rebound_velocity": com_vy, "rebound_ratio": com_vy / speed,
            "fragment_sizes": sorted(frag_count.tolist(), reverse=True), "wall_seconds": elapsed}


def threshold(rows) -> float:
    """Slowest speed at which the largest fragment holds under half the mass (nan: none)."""
    broken = [r["speed"] for r in rows if r["largest_share"] < 0.5]
    return min(broken) if broken else math.nan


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
