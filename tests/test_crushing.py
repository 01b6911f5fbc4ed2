"""Crushing (Rittinger + Gaudin-Schuhmann), the debris pool and mass conservation."""

import numpy as np
import pytest
import taichi as ti
from scipy import stats

from app.backend import init_taichi
from ti_sim import crushing
from ti_sim.fields import read_fields


def gs_cdf_above_dust(x, m, x_dust, x_max):
    """Mass fraction P(x) = (x / x_max)^m, truncated to the debris range [x_dust, x_max]."""
    low = (x_dust / x_max) ** m
    return (np.clip(x / x_max, 0, 1) ** m - low) / (1.0 - low)


@pytest.mark.parametrize("m", [0.8, 1.6])
def test_piece_sizes_follow_gaudin_schuhmann_by_mass(arch, m):
    """Pieces drawn by the solver's sampler carry mass ~x^3; keeping each with probability
    (x / x_max)^3 gives mass-weighted draws, which must follow P(x) (KS test)."""
    n, x_dust, x_max = 100_000, 0.01, 0.06
    sizes = ti.field(ti.f32, n)

    @ti.kernel
    def draw():
        for k in sizes:
            sizes[k] = crushing.piece_size_ti(crushing.hash_uniform(k, 7, 3), m, x_dust, x_max)

    draw()
    x = sizes.to_numpy().astype(np.float64)
    assert x.min() >= x_dust * (1 - 1e-5) and x.max() <= x_max * (1 + 1e-5), "sizes outside [x_dust, x_max]"
    keep = np.random.default_rng(0).random(n) < (x / x_max) ** 3
    result = stats.kstest(x[keep], lambda v: gs_cdf_above_dust(v, m, x_dust, x_max))
    assert result.pvalue > 0.01, f"KS p = {result.pvalue:.4f} for m = {m} ({keep.sum()} mass-weighted draws)"


def test_top_size_falls_with_energy_and_crush_threshold_is_where_it_reaches_the_element_size(cpu):
    volume, m, x_min, gamma = 1e-3, 0.8, 1e-5, 1.0
    size = volume ** (1 / 3)
    threshold = float(crushing.crush_energy(np.array([volume]), m, x_min, gamma)[0])
    energies = threshold * np.array([0.5, 0.99, 1.01, 2.0, 10.0, 100.0])
    out = ti.field(ti.f32, len(energies))

    @ti.kernel
    def solve(e: ti.types.ndarray()):
        for k in out:
            out[k] = crushing.top_size_ti(e[k], volume, size, m, x_min, gamma)

    solve(energies.astype(np.float32))
    x_max = out.to_numpy()
    assert np.all(np.diff(x_max) <= 0), f"x_max must not grow with energy: {x_max}"
    assert x_max[1] >= size * (1 - 1e-4) and x_max[2] < size, \
        f"below the threshold x_max {x_max[1]:.5f} >= d = {size:.5f}; above it {x_max[2]:.5f} < d"
    host = [crushing.top_size(e, volume, m, x_min, gamma) for e in energies[2:]]
    assert np.allclose(x_max[2:], host, rtol=1e-4), f"kernel {x_max[2:]} vs host bisection {host}"
    # Rittinger: the surface made equals E / gamma
    for e, x in zip(energies[2:], x_max[2:]):
        made = 6 * volume * (crushing.surface_per_volume(x, m, x_min) - 1 / size)
        assert made == pytest.approx(e / gamma, rel=1e-3), "new surface differs from E / gamma"


@pytest.fixture(scope="module")
def pillar_run():
    """The pillar scene run for 20 frames (2/3 s) without rendering: the ball crushes the
    column in frame 0, the falling column crushes more from frame 8 on, and the first pieces
    fall asleep on the ground from frame 16 (1,556 asleep of 102,814 by frame 19)."""
    init_taichi("cpu", log_level=ti.WARN)
    from scenes import get_scene
    from ti_sim.build import build_simulation
    sim = build_simulation(get_scene("pillar"), with_pieces=False)
    world = sim.world
    records = []
    for _ in range(20):
        sim.step_frame(1 / 30)
        records.append(world.stats())
    pool = read_fields(world.debris, names=("x", "v", "state", "mass", "size"))
    debris = {name: value[:records[-1].debris_alive] for name, value in pool.items()}
    alive = read_fields(world.state, names=("alive",))["alive"]
    debris["element_mass"] = world.model.host["mass"].astype(np.float64)[alive == 1].sum()
    debris["dust_mass"] = float(world.state.mass_to_dust[None])
    yield world, records, debris
    ti.reset()


def test_mass_is_conserved_through_crushing(pillar_run):
    world, records, debris = pillar_run
    assert records[-1].elements_crushed > 0, "the pillar scene must crush elements"
    # exact ledger, summed in float64 on the host: every piece's float32 mass counted
    total = debris["element_mass"] + debris["mass"].astype(np.float64).sum() + debris["dust_mass"]
    assert total == pytest.approx(world.total_mass, rel=1e-6), \
        f"elements + debris + dust = {total} kg, object {world.total_mass} kg"
    # the per-frame --stats figures are float32 reductions over up to ~1e5 pieces
    for r in records:
        frame_total = r.mass_elements + r.mass_debris + r.mass_dust
        assert frame_total == pytest.approx(world.total_mass, rel=1e-5), \
            f"t = {r.t:.3f}: elements {r.mass_elements} + debris {r.mass_debris} + dust {r.mass_dust} != {world.total_mass} kg"


def test_debris_stays_above_ground_and_sleepers_rest(pillar_run):
    _, records, debris = pillar_run
    assert records[-1].debris_alive > 0, "crushing should have spawned debris"
    assert debris["x"][:, 1].min() >= 0.0, f"debris below the ground: y = {debris['x'][:, 1].min():.4f} m"
    asleep = debris["state"] == 2
    assert asleep.any(), "some pieces should be asleep on the ground by the last frame"
    assert np.all(np.abs(debris["v"][asleep]) == 0.0), "sleeping pieces must not move"
    assert np.all(debris["size"] >= world_dust_size()), "pieces below the dust size must be dust"


def test_crushing_spends_each_element_exactly(cpu):
    """The struck pillar's first two frames: elements crush into debris and dust, and every
    kilogram is in a live element, a debris piece or the dust ledger (summed in float64 on the
    host), and the dust grid received what the ledger sent (float32 sums: 1e-4). The Vulkan
    rerun test (test_determinism) checks the same ledger there from the --stats figures."""
    from ti_sim.build import build_simulation
    from .bodies import STRUCK_FRAME, pillar_struck_at_once
    sim = build_simulation(pillar_struck_at_once(), with_pieces=False)
    world = sim.world
    for _ in range(2):
        sim.step_frame(STRUCK_FRAME)
    s = world.stats()
    assert s.elements_crushed > 0 and s.debris_alive > 0 and s.mass_dust > 0.0, f"the ball should crush: {s}"
    alive = read_fields(world.state, names=("alive",))["alive"]
    elements = world.model.host["mass"].astype(np.float64)[alive == 1].sum()
    pieces = world.debris.mass.to_numpy()[:s.debris_alive].astype(np.float64).sum()
    dust = float(world.state.mass_to_dust[None])
    assert elements + pieces + dust == pytest.approx(world.total_mass, rel=1e-6), \
        f"elements {elements} + debris {pieces} + dust {dust} kg vs {world.total_mass} kg"
    assert sim.dust.mass_balance()["injected"] == pytest.approx(dust, rel=1e-4), \
        f"the dust grid got {sim.dust.mass_balance()['injected']} kg, the ledger sent {dust} kg"


def world_dust_size():
    from scenes import get_scene
    return get_scene("pillar").crush.dust_size * (1 - 1e-5)


def test_scene_without_crushing_or_dust_allocates_neither(cpu):
    from scenes import get_scene
    from ti_sim.build import build_simulation
    world = build_simulation(get_scene("drop"), with_pieces=False).world
    assert not world.crushing and not hasattr(world, "debris"), "drop must not allocate a debris pool"
    assert world.dust is None and not world.has_dust, "drop must not allocate a dust grid or compile its stage"
    assert world.stats().debris_alive == 0


def test_full_debris_pool_sends_the_rest_to_dust_and_keeps_mass(cpu):
    import dataclasses
    from scenes import get_scene
    from ti_sim.build import build_simulation
    base = get_scene("pillar")
    scene = dataclasses.replace(base, crush=dataclasses.replace(base.crush, debris_capacity=500),
                                dust=dataclasses.replace(base.dust, enabled=False))
    sim = build_simulation(scene, with_pieces=False)
    world = sim.world
    for _ in range(5):
        sim.step_frame(1 / 30)
    s = world.stats()
    assert s.debris_alive == 500 and s.debris_overflow > 0, f"pool of 500 should overflow: {s}"
    mass = world.model.mass.to_numpy().astype(np.float64)[world.state.alive.to_numpy() == 1].sum()
    debris = world.debris.mass.to_numpy().astype(np.float64)[:500].sum()
    total = mass + debris + float(world.state.mass_to_dust[None])
    assert total == pytest.approx(world.total_mass, rel=1e-6), f"ledger {total} kg vs {world.total_mass} kg"


def test_debris_never_sinks_and_sleepers_stay_put_over_1000_frames(cpu):
    """Debris thrown down hard at the ground and at a standing wall, 1,000 frames of debris
    steps (the elements stay at rest): no piece ends below the ground, sleepers do not move."""
    import dataclasses
    from scenes import get_scene
    from ti_sim.build import build_simulation
    from ti_sim.config import CrushConfig
    scene = dataclasses.replace(get_scene("wall"), crush=CrushConfig(enabled=True, debris_capacity=5000),
                                dust=dataclasses.replace(get_scene("wall").dust, enabled=False))
    world = build_simulation(scene, with_pieces=False).world
    pool, n = world.debris, 5000
    rng = np.random.default_rng(1)
    x = rng.uniform((-2.5, 0.2, -1.0), (2.5, 3.0, 1.0), (n, 3)).astype(np.float32)
    v = rng.normal((0, -8, 0), 6, (n, 3)).astype(np.float32)
    for name, value in (("x", x), ("v", v), ("q", np.tile(np.float32([1, 0, 0, 0]), (n, 1))),
                        ("spin", np.zeros((n, 3), np.float32)), ("size", np.full(n, 0.02, np.float32)),
                        ("mass", np.full(n, 0.01, np.float32)), ("parent", np.zeros(n, np.int32)),
                        ("state", np.ones(n, np.int32)), ("still", np.zeros(n, np.int32))):
        getattr(pool, name).from_numpy(value)
    pool.count[None] = n
    world.substep(world.dt_max, 0.0, 0.0)  # grid and neighbour lists
    frame = 1.0 / 30.0
    asleep_at = None
    for step in range(1000 * 4):  # 4 debris steps per frame of 1/30 s
        world.integrator.run_stage("debris", world.dt_max, 0.0, frame / 4)
        if step == 3000:
            state = pool.state.to_numpy()
            asleep_at = (state == 2, pool.x.to_numpy().copy())
    y = pool.x.to_numpy()[:, 1]
    assert y.min() >= 0.0, f"{int((y < 0).sum())} pieces below the ground (lowest {y.min():.4f} m)"
    asleep, where = asleep_at
    assert asleep.sum() > n // 2, f"most pieces should sleep on the ground by then ({asleep.sum()} of {n})"
    still_asleep = asleep & (pool.state.to_numpy() == 2)
    assert np.array_equal(pool.x.to_numpy()[still_asleep], where[still_asleep]), "a sleeping piece moved"
