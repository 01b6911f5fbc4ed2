"""Control of the broken shape (ti_sim/control.py): the map, the hierarchy and the measures on
synthetic cases with known answers."""
import numpy as np
import pytest

from app.backend import init_taichi
from ti_sim.config import ConfigError
from ti_sim.control import (CUT_CLEARANCE, brittleness_from_pixels, fragments, hard_regions, hierarchy_levels,
                            load_map, project_map, report, strength_scale)


def lattice(nx, ny, nz, spacing=0.1):
    """Cubic lattice of element centres with face-neighbour bonds (i < j)."""
    idx = np.arange(nx * ny * nz).reshape(nx, ny, nz)
    g = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1)
    positions = (g.reshape(-1, 3) + 0.5) * spacing
    bonds = []
    for axis in range(3):
        a = np.take(idx, np.arange(idx.shape[axis] - 1), axis=axis).ravel()
        b = np.take(idx, np.arange(1, idx.shape[axis]), axis=axis).ravel()
        bonds.append(np.stack([a, b], 1))
    bonds = np.sort(np.concatenate(bonds), axis=1)
    return positions, bonds


def test_colour_and_grey_maps_read_by_the_convention():
    red, blue = (255, 0, 0), (0, 0, 255)
    rgb = np.array([[red, blue, (128, 0, 128)]], np.uint8)
    assert np.allclose(brittleness_from_pixels(rgb, "t"), [[0.0, 1.0, 0.5]], atol=1e-2)
    grey = np.array([[0, 64, 255]], np.uint8)
    assert np.allclose(brittleness_from_pixels(grey, "t"), [[0.0, 64 / 255, 1.0]])
    # a greyscale picture saved as RGB reads as grey, not as purple
    grey_rgb = np.repeat(grey[..., None], 3, axis=2)
    assert np.allclose(brittleness_from_pixels(grey_rgb, "t"), brittleness_from_pixels(grey, "t"))


def test_bad_maps_are_one_sentence_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_map(str(tmp_path / "missing.png"))
    junk = tmp_path / "junk.png"
    junk.write_bytes(b"not an image at all")
    with pytest.raises(ConfigError, match="is not an image"):
        load_map(str(junk))
    with pytest.raises(ConfigError, match="empty"):
        brittleness_from_pixels(np.zeros((0, 5), np.uint8), "t")
    with pytest.raises(ConfigError, match="single 2D picture"):
        brittleness_from_pixels(np.zeros((4, 4, 7), np.uint8), "t")


def test_projection_averages_over_the_footprint():
    """Left half of the image hard, right half brittle, projected along z over [0, 1]^2."""
    img = np.zeros((100, 100))
    img[:, 50:] = 1.0
    positions = np.array([[0.2, 0.5, 0.0], [0.8, 0.5, 0.0], [0.5, 0.5, 0.0]])
    radii = np.array([0.05, 0.05, 0.1])
    b = project_map(img, positions, radii, "z", (0, 0, -1), (1, 1, 1))
    assert b[0] == pytest.approx(0.0) and b[1] == pytest.approx(1.0)
    assert b[2] == pytest.approx(0.5, abs=0.06)     # straddles the edge: the average
    with pytest.raises(ConfigError, match="axis"):
        project_map(img, positions, radii, "w", (0, 0, 0), (1, 1, 1))


def two_region_case(levels=5):
    """A 16 x 8 x 2 bar: the left half hard (b = 0.1), the right half brittle (b = 0.9)."""
    positions, bonds = lattice(16, 8, 2)
    b = np.where(positions[:, 0] < 0.8, 0.1, 0.9).astype(np.float32)
    bond_levels, labels = hierarchy_levels(positions, bonds, b, levels, spacing=0.1)
    return positions, bonds, b, bond_levels, labels


def test_hierarchy_levels_in_range_and_respect_the_map():
    levels = 5
    positions, bonds, b, bond_levels, labels = two_region_case(levels)
    assert bond_levels.shape == (len(bonds),)
    assert bond_levels.min() >= 0 and bond_levels.max() <= levels
    hard = b < 0.5
    inside_hard = hard[bonds[:, 0]] & hard[bonds[:, 1]]
    inside_brittle = ~hard[bonds[:, 0]] & ~hard[bonds[:, 1]]
    across = hard[bonds[:, 0]] != hard[bonds[:, 1]]
    # the hard region stays one group down to the finest level: its bonds are never cut
    assert np.all(bond_levels[inside_hard] == levels)
    assert len(np.unique(labels[levels][hard])) == 1
    # the brittle region is split to more levels, from the first cut on, but no cut comes
    # within CUT_CLEARANCE spacings of the hard half (x < 0.8): it keeps its surroundings
    assert len(np.unique(labels[levels][~hard])) >= 2 ** (levels - 2)
    assert bond_levels[inside_brittle].min() == 0
    assert np.all(bond_levels[across] == levels)
    cut = bond_levels < levels
    midpoints = 0.5 * (positions[bonds[cut, 0], 0] + positions[bonds[cut, 1], 0])
    # last hard centre x = 0.75; the plane is >= CUT_CLEARANCE spacings past it, a cut bond's
    # midpoint at most half a spacing before the plane
    assert midpoints.min() >= 0.75 + CUT_CLEARANCE * 0.1 - 0.05 - 1e-9, midpoints.min()
    # p: the level factor (coarse cuts weakest, never-cut bonds pH) times the map factor
    # m(b) = 1 - (1 - p0/pH) b; flat is pH m(b), the same without the hierarchy
    bond_b = 0.5 * (b[bonds[:, 0]] + b[bonds[:, 1]])
    m_hard, m_brittle = 1 - 0.75 * 0.1, 1 - 0.75 * 0.9
    p = strength_scale("hierarchy", bond_levels, bond_b, 0.4, 1.6, 2.0, levels)
    assert np.allclose(p[inside_hard], 1.6 * m_hard)
    assert p[bond_levels == 0] == pytest.approx(0.4 * m_brittle)
    flat = strength_scale("flat", bond_levels, bond_b, 0.4, 1.6, 2.0, levels)
    assert flat[inside_hard] == pytest.approx(1.6 - 1.2 * 0.1)
    assert flat[inside_brittle] == pytest.approx(1.6 - 1.2 * 0.9)
    assert np.all(p <= flat + 1e-6)
    assert np.all(strength_scale("none", bond_levels, bond_b, 0.4, 1.6, 2.0, levels) == 1.0)


def test_fragments_and_report_on_a_cut_bar():
    positions, bonds, b, _, _ = two_region_case()
    intact = np.ones(len(bonds), bool)
    # cut the bar across x = 1.2 (inside the brittle half) and break one hard bond
    cut = (positions[bonds[:, 0], 0] < 1.2) & (positions[bonds[:, 1], 0] > 1.2)
    intact[cut] = False
    hard_bond = np.nonzero((b[bonds[:, 0]] < 0.5) & (b[bonds[:, 1]] < 0.5))[0][0]
    intact[hard_bond] = False
    labels = fragments(len(positions), bonds, intact)
    assert len(np.unique(labels)) == 2
    regions = hard_regions(bonds, b)
    assert len(regions) == 1 and len(regions[0]) == int((b < 0.5).sum())
    r = report(bonds, intact, b)
    assert r["fragments"] == 2
    assert r["hard_regions_intact"] == 1.0      # one broken bond does not split it
    n_hard_bonds = int(((b[bonds[:, 0]] < 0.5) & (b[bonds[:, 1]] < 0.5)).sum())
    assert r["hard_broken_share"] == pytest.approx(1 / n_hard_bonds)
    assert r["median_fragment_elements"] == pytest.approx(192.0)   # d50 of fragments 192 and 64


# ------------------------------------------------------------------ the statue, simulated
WEAK, MEDIUM, STRONG = 4.0, 8.0, 16.0


@pytest.fixture(scope="module")
def statue_trials():
    """The statue struck at three speeds under the hierarchy and once (weak) under the flat
    map, each measured 0.4 s later (ti_sim.control.trial; one World for all)."""
    import dataclasses

    import taichi as ti

    from scenes.statue import SCENE, ball
    from ti_sim.build import build_simulation
    from ti_sim.control import trial
    init_taichi("cpu", log_level=ti.WARN)
    built = build_simulation(SCENE)
    runs = {}
    for mode, speed in (("hierarchy", WEAK), ("hierarchy", MEDIUM), ("hierarchy", STRONG),
                        ("flat", WEAK)):
        runs[mode, speed] = trial(built.world, built.control,
                                  dataclasses.replace(ball(speed), time=0.0), mode, 0.4)
        r = runs[mode, speed]
        print(f"{mode} {speed} m/s: {r['fragments']} fragments, d50 "
              f"{r['median_fragment_elements']}, hard broken {r['hard_broken_share']:.3f}, "
              f"intact {r['hard_regions_intact']:.2f}, attached {r['hard_regions_attached']:.2f}")
    yield runs
    ti.reset()


def test_statue_keeps_head_and_arms_with_the_hierarchy_and_loses_them_flat(statue_trials):
    """A weak impact: with the hierarchy the head and both arms stay whole and on the statue
    (on a piece at least twice their size); with the map applied flat they break off."""
    hier, flat = statue_trials["hierarchy", WEAK], statue_trials["flat", WEAK]
    assert len(hier["hard_regions"]) == 3            # head and two arms
    assert hier["hard_regions_attached"] == 1.0
    assert flat["hard_regions_attached"] == 0.0, flat


@pytest.mark.parametrize("speed", [WEAK, STRONG])
def test_statue_hard_parts_stay_whole(statue_trials, speed):
    """At a weak and a strong impact the painted hard parts (head, arms) each stay in one
    piece, with under 1 % of their own bonds broken."""
    r = statue_trials["hierarchy", speed]
    assert r["hard_broken_share"] < 0.01, r["hard_broken_share"]
    assert r["hard_regions_intact"] == 1.0, r["hard_regions"]


def test_statue_strong_impact_breaks_smaller(statue_trials):
    """A strong impact yields small fragments, a weak one only large ones: the fragment count
    rises over three speeds and the element-weighted median fragment size (d50) of both the
    medium and the strong impact is well below the weak one's.

    Between the medium and the strong impact the d50 is not ordered: it is set by whether one
    large piece holds together, which single runs decide chaotically (two builds of the same
    model, differing only in float rounding, gave d50 98 and 52 at 8 m/s against 48 and 49
    at 16 m/s); bench control reports the full curve."""
    runs = [statue_trials["hierarchy", s] for s in (WEAK, MEDIUM, STRONG)]
    d50 = [r["median_fragment_elements"] for r in runs]
    count = [r["fragments"] for r in runs]
    assert d50[1] < 0.75 * d50[0] and d50[2] < 0.75 * d50[0], d50
    assert count[0] < count[1] < count[2], count


def test_mesh_vertex_colours_give_the_brittleness():
    """Without a map, a mesh's vertex colours (red hard, blue brittle) are read at the surface
    vertex nearest each element."""
    import trimesh

    from ti_sim.control import mesh_brittleness
    box = trimesh.creation.box(extents=(2.0, 1.0, 1.0))
    colours = np.where(box.vertices[:, :1] < 0, [[255, 0, 0, 255]], [[0, 0, 255, 255]])
    box.visual = trimesh.visual.ColorVisuals(box, vertex_colors=colours.astype(np.uint8))
    inside = np.array([[-0.8, 0.0, 0.0], [0.8, 0.0, 0.0]])
    assert np.allclose(mesh_brittleness(box, inside), [0.0, 1.0])
    assert mesh_brittleness(trimesh.creation.box(), inside) is None


def test_releveling_changes_the_hierarchy_depth():
    from ti_sim.config import ControlConfig
    from ti_sim.control import ControlPlan
    positions, bonds, b, levels5, _ = two_region_case(5)
    plan = ControlPlan(ControlConfig(mode="hierarchy", levels=5), b, bonds, levels5, positions, 0.1)
    plan.set_levels(3)
    assert plan.bond_levels.max() == 3 and plan.config.levels == 3
    assert plan.scale().max() == pytest.approx(1.6 * (1 - 0.75 * 0.1))   # a hard bond at level H
