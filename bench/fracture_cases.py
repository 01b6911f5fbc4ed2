"""The fracture bench's cases (what tests/test_fracture.py imports): the brittle sphere, one
drop, and the measures of its fragments (see bench/fracture.py for the picture they test)."""
import math
import os
import time

import numpy as np
import trimesh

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
