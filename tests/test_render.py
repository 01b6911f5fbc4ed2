"""Fragment rendering against the uncut mesh: an intact object looks like its mesh, broken
bonds show crack faces, and intact bonds weld neighbouring pieces without seams.

One small box (1 x 0.6 x 0.4 m, ~120 elements) is packed once per module and drawn on the
CPU backend through one Rasterizer and one set of input fields: a second Rasterizer, or new
input fields, would compile every raster kernel again (tens of seconds on a 2-core machine),
and one rasterizer guarantees identical settings for both renders.
"""
import numpy as np
import pytest
import taichi as ti
import trimesh
from scipy.spatial import cKDTree

from app.backend import init_taichi
from ti_render.camera import Camera
from ti_render.fragments import ALWAYS_CRACK, CRACK, HIDDEN, SURFACE, FragmentMesh
from ti_render.raster import Rasterizer
from ti_sim.config import MaterialConfig, SolverConfig
from ti_sim.packing import pack_mesh
from ti_sim.world import World

RES = (160, 90)
SPACING = 0.12
EXTENTS = (1.0, 0.6, 0.4)
CENTRE = (0.0, 0.5, 0.0)  # the box spans y = 0.2 .. 0.8, clear of the ground
SURFACE_RGB = (0.6, 0.6, 0.6)
CRACK_RGB = (0.1, 0.9, 0.1)  # green: no other material, the ground or the sky is green

# at-rest comparison: pixels differing by more than PIXEL_TOL / 255 in any channel may make
# up at most BAD_FRACTION of the image (anti-aliasing-free silhouettes can move by a pixel
# where the cut mesh has extra vertices on an outline edge)
PIXEL_TOL = 3
BAD_FRACTION = 0.002


def box_mesh():
    box = trimesh.creation.box(extents=EXTENTS)
    box.apply_translation(CENTRE)
    return box


class Inputs:
    """Caller-owned triangle fields big enough for either mesh, reused for every render."""

    def __init__(self, n_vertices, n_triangles):
        self.vertices = ti.Vector.field(3, ti.f32, n_vertices)
        self.triangles = ti.Vector.field(3, ti.i32, n_triangles)
        self.material = ti.field(ti.i32, n_triangles)
        self.n_triangles = 0

    def load(self, vertices, triangles, material):
        v = np.zeros(self.vertices.shape + (3,), np.float32)
        t = np.zeros(self.triangles.shape + (3,), np.int32)
        m = np.zeros(self.material.shape, np.int32)
        v[:len(vertices)], t[:len(triangles)], m[:len(material)] = vertices, triangles, material
        self.vertices.from_numpy(v)
        self.triangles.from_numpy(t)
        self.material.from_numpy(m)
        self.n_triangles = len(triangles)


class Rig:
    def __init__(self):
        self.mesh = box_mesh()
        self.packing = pack_mesh(self.mesh, spacing=SPACING, with_pieces=True)
        self.world = World(self.packing, MaterialConfig(), SolverConfig(gravity=(0.0, 0.0, 0.0)))
        self.fragments = FragmentMesh(self.packing, self.world.model, self.world.state)
        fm = self.fragments
        self.inputs = Inputs(max(fm.n_vertices, len(self.mesh.vertices)),
                             max(fm.n_triangles, len(self.mesh.faces)))
        self.raster = Rasterizer(RES, max_vertices=self.inputs.vertices.shape[0],
                                 max_triangles=self.inputs.triangles.shape[0], max_spheres=1,
                                 shadow_res=512)
        self.raster.set_material_colors(surface=SURFACE_RGB, crack=CRACK_RGB)
        self.raster.set_shadow_bounds(CENTRE, 1.5)
        self.camera = Camera(eye=(1.3, 1.3, 2.2), target=CENTRE, fov_y_deg=40.0)
        self.triangle_bond = fm.triangle_bond.to_numpy()
        self.rest_vertices = self.packing.piece_vertices.astype(np.float64)
        self.owner = self.packing.piece_vertex_element

    def _draw(self):
        w = self.world
        self.raster.render(self.camera, self.inputs.vertices, self.inputs.triangles, self.inputs.material,
                           self.inputs.n_triangles, w.state.proj_x, w.state.proj_radius, w.n_projectiles)
        return self.raster.to_numpy_rgb8().astype(np.int32), int((self.raster.visibility() >= 0).sum())

    def render_uncut(self):
        faces = np.asarray(self.mesh.faces)
        self.inputs.load(np.asarray(self.mesh.vertices), faces, np.full(len(faces), SURFACE))
        return self._draw()

    def render_fragments(self):
        fm = self.fragments
        fm.update()
        self.inputs.load(fm.vertices.to_numpy(), self.packing.piece_triangles, fm.triangle_material.to_numpy())
        return self._draw()


@pytest.fixture(scope="module")
def rig():
    init_taichi("cpu", log_level=ti.WARN)
    yield Rig()
    ti.reset()


@pytest.fixture
def fresh(rig):
    """The rig with the world back at rest (all bonds intact, no motion)."""
    rig.world.reset()
    yield rig
    rig.world.reset()


def crack_pixels(rgb8):
    r, g, b = rgb8[..., 0], rgb8[..., 1], rgb8[..., 2]
    return (g > r + 40) & (g > b + 40)


def test_fragmented_object_at_rest_renders_like_its_mesh(fresh):
    rig = fresh
    assert rig.packing.n_elements > 50 and rig.packing.n_bonds > 100, "test setup: packing too small"
    uncut, uncut_cov = rig.render_uncut()
    pieces, pieces_cov = rig.render_fragments()
    assert uncut_cov > 0.05 * RES[0] * RES[1], f"test setup: the box covers only {uncut_cov} px"
    diff = np.abs(uncut - pieces).max(axis=2)
    bad = int((diff > PIXEL_TOL).sum())
    fraction = bad / diff.size
    assert fraction < BAD_FRACTION, (
        f"{bad} of {diff.size} pixels ({100 * fraction:.3f} %, allowed {100 * BAD_FRACTION:.1f} %) differ "
        f"by more than {PIXEL_TOL}/255; max difference {diff.max()}/255, coverage {pieces_cov} px "
        f"fragments vs {uncut_cov} px uncut")
    assert abs(pieces_cov - uncut_cov) <= BAD_FRACTION * diff.size, (pieces_cov, uncut_cov)
    assert not crack_pixels(pieces).any(), f"{int(crack_pixels(pieces).sum())} crack-coloured pixels at rest"
    assert not crack_pixels(uncut).any(), "test setup: the crack colour occurs in the uncut render"


def test_broken_bonds_show_crack_faces(fresh):
    rig = fresh
    world, packing, fm = rig.world, rig.packing, rig.fragments
    uncut, _ = rig.render_uncut()

    pos = packing.positions.astype(np.float64)
    side_b = pos[:, 0] >= CENTRE[0]
    pairs = packing.bonds
    crossing = side_b[pairs[:, 0]] != side_b[pairs[:, 1]]
    assert 10 < crossing.sum() < len(pairs), f"test setup: {crossing.sum()} bonds cross x = 0"
    state = world.state.bond_state.to_numpy()
    state[:packing.n_bonds] = np.where(crossing, 1, 0)
    world.state.bond_state.from_numpy(state.astype(np.int32))
    shift = np.array([0.05, 0.0, 0.0])
    world.set_state(x=(pos + np.where(side_b[:, None], shift, 0.0)).astype(np.float32))

    cracked, _ = rig.render_fragments()
    material = fm.triangle_material.to_numpy()
    bond = rig.triangle_bond
    broken_ids = np.flatnonzero(crossing)
    on_broken = np.isin(bond, broken_ids)
    on_intact = (bond >= 0) & ~on_broken
    assert on_broken.any(), "no interior face belongs to a broken bond"
    assert (material[on_broken] == CRACK).all(), \
        f"{int((material[on_broken] != CRACK).sum())} of {on_broken.sum()} faces of broken bonds are not CRACK"
    assert (material[on_intact] == HIDDEN).all(), \
        f"{int((material[on_intact] != HIDDEN).sum())} faces of intact bonds are not hidden"
    assert (material[bond == -1] == SURFACE).all(), "mesh-surface faces changed material"
    assert set(np.flatnonzero(material == CRACK)) <= set(np.flatnonzero(on_broken | (bond == ALWAYS_CRACK))), \
        "CRACK faces outside the broken bonds (and unbonded slivers)"

    # welding must not pull vertices across the crack: each side moved rigidly
    vertices = fm.vertices.to_numpy().astype(np.float64)
    expected = rig.rest_vertices + np.where(side_b[rig.owner][:, None], shift, 0.0)
    error = np.abs(vertices - expected).max()
    assert error < 1e-5, f"a vertex is {error:.3g} m away from its side's rigid motion (welded across the crack?)"

    shown = int(crack_pixels(cracked).sum())
    assert shown >= 20, f"only {shown} crack-coloured pixels after opening a 5 cm crack"
    assert not crack_pixels(uncut).any(), "test setup: the crack colour occurs in the uncut render"


def small_rotation(axis, angle):
    axis = np.asarray(axis, np.float64) / np.linalg.norm(axis)
    return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])  # (w, x, y, z)


def test_intact_bonds_weld_pieces_without_seams(fresh):
    rig = fresh
    world, packing, fm = rig.world, rig.packing, rig.fragments
    _, rest_cov = rig.render_fragments()

    # the element with the most vertices on the front face (z = +0.2), away from the outline
    front = np.abs(rig.rest_vertices[:, 2] - (CENTRE[2] + EXTENTS[2] / 2)) < 1e-6
    centre_dist = np.linalg.norm(packing.positions[:, :2] - np.array(CENTRE[:2]), axis=1)
    counts = np.bincount(rig.owner[front], minlength=packing.n_elements)
    candidates = np.flatnonzero(counts >= 3)
    assert candidates.size, "test setup: no element has a face on the front of the box"
    element = int(candidates[np.argmin(centre_dist[candidates])])

    x = packing.positions.astype(np.float64).copy()
    x[element] += (1.0e-3, -0.6e-3, 0.4e-3)
    q = np.tile([1.0, 0.0, 0.0, 0.0], (packing.n_elements, 1))
    q[element] = small_rotation((0.3, 1.0, 0.5), 2.0e-3)
    world.set_state(x=x.astype(np.float32), q=q.astype(np.float32))
    _, deformed_cov = rig.render_fragments()
    vertices = fm.vertices.to_numpy().astype(np.float64)

    moved = np.linalg.norm(vertices - rig.rest_vertices, axis=1)
    assert moved[rig.owner == element].min() > 1e-4, "test setup: the perturbed element's vertices did not move"

    # copies of one rest vertex in pieces whose elements are bonded (all bonds are intact)
    bonded = {tuple(p) for p in packing.bonds.tolist()}
    pairs = cKDTree(rig.rest_vertices).query_pairs(1e-6, output_type="ndarray")
    a, b = rig.owner[pairs[:, 0]], rig.owner[pairs[:, 1]]
    keep = np.array([(min(i, j), max(i, j)) in bonded for i, j in zip(a, b)], bool)
    pairs = pairs[keep]
    touched = (rig.owner[pairs[:, 0]] == element) | (rig.owner[pairs[:, 1]] == element)
    assert touched.sum() >= 10, f"test setup: only {touched.sum()} shared vertices on the perturbed element"
    on_surface = np.zeros(fm.n_vertices, bool)
    on_surface[packing.piece_triangles[rig.triangle_bond == -1].ravel()] = True

    gap = np.linalg.norm(vertices[pairs[:, 0]] - vertices[pairs[:, 1]], axis=1)
    rest_gap = np.linalg.norm(rig.rest_vertices[pairs[:, 0]] - rig.rest_vertices[pairs[:, 1]], axis=1)
    open_ = gap > rest_gap + 1e-6
    surface_pair = on_surface[pairs[:, 0]] | on_surface[pairs[:, 1]]
    assert not open_[surface_pair].any(), (
        f"{int(open_[surface_pair].sum())} of {int(surface_pair.sum())} shared surface vertices split "
        f"apart (worst {gap[surface_pair].max():.3g} m) under a small elastic deformation")
    assert not open_.any(), (
        f"{int(open_.sum())} of {len(pairs)} shared interior vertices split apart (worst {gap.max():.3g} m)")
    assert abs(deformed_cov - rest_cov) <= 2, \
        f"coverage changed from {rest_cov} to {deformed_cov} px: background shows through a seam?"


def test_bench_render_error_measures_match_their_closed_forms():
    """bench render's image errors (bench/render.py): a uniform offset of one 8-bit step is an
    rmse and a worst-tile rmse of 1/255 and no flicker; one 8x8 tile off by 16 steps in a
    64x64 image is an rmse of 16/255/8 and a tile rmse of 16/255; an error that flips sign
    from frame to frame by one step flickers by 2/255."""
    from bench.render import image_errors
    reference = [np.full((64, 64, 3), 100, np.uint8) for _ in range(3)]
    offset = [r + np.uint8(1) for r in reference]
    e = image_errors(offset, reference)
    assert e["rmse"] == pytest.approx(1 / 255) and e["tile_rmse"] == pytest.approx(1 / 255)
    assert e["flicker"] == pytest.approx(0.0, abs=1e-12)
    tile = [r.copy() for r in reference]
    for t in tile:
        t[8:16, 24:32] += 16
    e = image_errors(tile, reference)
    assert e["rmse"] == pytest.approx(16 / 255 / 8) and e["tile_rmse"] == pytest.approx(16 / 255)
    flip = [reference[0] + np.uint8(1), reference[1] - np.uint8(1), reference[2] + np.uint8(1)]
    assert image_errors(flip, reference)["flicker"] == pytest.approx(2 / 255)
