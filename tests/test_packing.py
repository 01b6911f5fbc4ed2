"""Invariants and closed forms of the element packing (cells, bonds, pieces, cache)."""
import numpy as np
import pytest
import trimesh
from scipy.spatial import Delaunay

from ti_sim.cache import cache_key, cached
from ti_sim.packing import Packing, PackingError, pack_mesh, packing_from_points

BOX_EXTENTS = (1.0, 0.6, 0.3)
BOX_SPACING = 0.1


@pytest.fixture(scope="module")
def box_mesh():
    return trimesh.creation.box(extents=BOX_EXTENTS)


@pytest.fixture(scope="module")
def box_packing(box_mesh):
    return pack_mesh(box_mesh, BOX_SPACING, seed=3)


@pytest.fixture(scope="module")
def sphere_mesh():
    return trimesh.creation.icosphere(subdivisions=2, radius=0.5)


@pytest.fixture(scope="module")
def sphere_packing(sphere_mesh):
    return pack_mesh(sphere_mesh, 0.12, seed=1)


@pytest.fixture(scope="module")
def cylinder_mesh():
    return trimesh.creation.cylinder(radius=0.3, height=0.5, sections=20)


@pytest.fixture(scope="module")
def cylinder_packing(cylinder_mesh):
    return pack_mesh(cylinder_mesh, 0.1, seed=2)


ALL_CASES = ["box", "sphere", "cylinder"]


@pytest.fixture(params=ALL_CASES)
def case(request, box_mesh, box_packing, sphere_mesh, sphere_packing, cylinder_mesh,
         cylinder_packing):
    return {"box": (box_mesh, box_packing), "sphere": (sphere_mesh, sphere_packing),
            "cylinder": (cylinder_mesh, cylinder_packing)}[request.param]


def triangle_areas(vertices, triangles):
    tri = vertices[triangles].astype(np.float64)
    return 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)


def test_shapes_and_dtypes(box_packing):
    p = box_packing
    n, b = p.n_elements, p.n_bonds
    assert p.positions.shape == (n, 3) and p.positions.dtype == np.float32
    assert p.radii.shape == (n,) and p.radii.dtype == np.float32
    assert p.volumes.shape == (n,) and p.volumes.dtype == np.float64
    assert p.bonds.shape == (b, 2) and p.bonds.dtype == np.int32
    assert p.bond_area.shape == (b,) and p.bond_centroid.shape == (b, 3)
    assert p.bond_polar_moment.shape == (b,)
    assert p.piece_triangles.dtype == np.int32 and p.piece_triangles.shape[1] == 3
    assert p.weld_elements.shape == (len(p.piece_vertices), 4)
    assert np.all(p.bonds[:, 0] < p.bonds[:, 1]), "bond pairs must be ordered i<j"
    order = np.lexsort((p.bonds[:, 1], p.bonds[:, 0]))
    assert np.array_equal(order, np.arange(b)), "bonds must be sorted lexicographically"
    assert len(np.unique(p.bonds, axis=0)) == b, "bonds must be unique"


def test_box_element_count_matches_grid(box_packing):
    expected = int(np.prod(np.round(np.array(BOX_EXTENTS) / BOX_SPACING)))
    assert box_packing.n_elements == expected, (
        f"a box of whole-spacing extents keeps every grid point: "
        f"{box_packing.n_elements} != {expected}")


def test_volumes_sum_to_mesh_volume(case):
    mesh, p = case
    assert np.all(p.volumes > 0), "every clipped cell must have positive volume"
    rel = abs(p.volumes.sum() - mesh.volume) / mesh.volume
    assert rel < 1e-6, f"cell volumes sum to {p.volumes.sum()} but the mesh holds {mesh.volume}"


def test_piece_volumes_match_cell_volumes(case):
    # Closed, outward-wound pieces give back the cell volume by the divergence theorem.
    _, p = case
    tri = p.piece_vertices[p.piece_triangles].astype(np.float64)
    owner = p.piece_vertex_element[p.piece_triangles[:, 0]]
    signed = np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0
    piece_volume = np.bincount(owner, signed, p.n_elements)
    err = np.abs(piece_volume - p.volumes).max() / p.volumes.mean()
    assert err < 1e-4, f"piece volumes differ from cell volumes by {err:.2e} of a mean cell"
    assert np.all(p.piece_vertex_element[p.piece_triangles] == owner[:, None]), (
        "a triangle must use only vertices of its own piece")


def test_surface_triangles_tile_mesh_surface(case):
    mesh, p = case
    areas = triangle_areas(p.piece_vertices, p.piece_triangles)
    surface = areas[p.piece_triangle_neighbor < 0].sum()
    assert abs(surface - mesh.area) / mesh.area < 1e-5, (
        f"surface triangles cover {surface} m^2, the mesh surface is {mesh.area} m^2")


def test_interior_faces_match_from_both_sides(case):
    _, p = case
    n = p.n_elements
    areas = triangle_areas(p.piece_vertices, p.piece_triangles)
    owner = p.piece_vertex_element[p.piece_triangles[:, 0]].astype(np.int64)
    other = p.piece_triangle_neighbor.astype(np.int64)
    inner = other >= 0
    forward = np.bincount(owner[inner] * n + other[inner], areas[inner], n * n).reshape(n, n)
    mismatch = np.abs(forward - forward.T).max()
    assert mismatch < 1e-4 * 0.1 ** 2, (
        f"faces of i toward j and of j toward i differ in area by up to {mismatch:.3e} m^2")
    # The bond area is that face area.
    i, j = p.bonds[:, 0], p.bonds[:, 1]
    assert np.allclose(p.bond_area, forward[i, j], rtol=1e-4, atol=1e-9), (
        "bond_area must equal the area of the shared piece faces")


def test_bonds_are_delaunay_neighbours(case):
    _, p = case
    tri = Delaunay(p.positions.astype(np.float64))
    edges = set()
    for simplex in tri.simplices:
        for a in range(4):
            for b in range(a + 1, 4):
                edges.add((min(simplex[a], simplex[b]), max(simplex[a], simplex[b])))
    missing = [tuple(bond) for bond in p.bonds.tolist() if tuple(bond) not in edges]
    assert not missing, f"{len(missing)} bonds are not Delaunay edges, e.g. {missing[:3]}"


def test_bond_centroid_on_bisector_plane(case):
    _, p = case
    x = p.positions.astype(np.float64)
    i, j = p.bonds[:, 0], p.bonds[:, 1]
    axis = x[j] - x[i]
    dist = np.linalg.norm(axis, axis=1)
    offset = np.einsum("ij,ij->i", p.bond_centroid - 0.5 * (x[i] + x[j]), axis) / dist
    assert np.abs(offset).max() < 1e-5, "bond centroids must lie on the bisector plane"
    # J of a plane region is at least that of a disc of the same area: A^2 / (2 pi).
    assert np.all(p.bond_polar_moment >= 0.999 * p.bond_area.astype(np.float64) ** 2
                  / (2 * np.pi)), "polar moment below the disc lower bound"


def test_no_overlap_and_radii(case):
    _, p = case
    x = p.positions.astype(np.float64)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    np.fill_diagonal(d, np.inf)
    r = p.radii.astype(np.float64)
    overlap = (r[:, None] + r[None] - d).max()
    assert overlap <= 1e-6, f"elements overlap by {overlap} m"
    assert np.allclose(r, 0.5 * d.min(axis=1), rtol=1e-5), "radius is half the nearest distance"


def test_sampling_is_jittered_not_a_lattice(box_packing):
    x = box_packing.positions.astype(np.float64)
    d = np.linalg.norm(x[:, None] - x[None], axis=2)
    np.fill_diagonal(d, np.inf)
    nearest = d.min(axis=1)
    assert nearest.std() > 0.03 * BOX_SPACING, (
        f"nearest-neighbour distances barely vary (std {nearest.std():.2e}); looks like a lattice")


def test_deterministic_for_same_seed(box_mesh, box_packing):
    again = pack_mesh(box_mesh, BOX_SPACING, seed=3)
    for name, value in box_packing.to_arrays().items():
        assert np.array_equal(value, getattr(again, name)), f"{name} differs between runs"
    other = pack_mesh(box_mesh, BOX_SPACING, seed=4, with_pieces=False)
    assert not np.array_equal(other.positions, box_packing.positions), "seed must matter"


def test_cache_round_trip(tmp_path, box_mesh):
    first = pack_mesh(box_mesh, 0.15, seed=5, cache_dir=str(tmp_path))
    files = list(tmp_path.glob("*.npz"))
    assert len(files) == 1, f"expected one cache file, found {files}"
    second = pack_mesh(box_mesh, 0.15, seed=5, cache_dir=str(tmp_path))
    for name, value in first.to_arrays().items():
        loaded = getattr(second, name)
        assert loaded.dtype == value.dtype and np.array_equal(loaded, value), (
            f"{name} changed through the cache")
    no_pieces = pack_mesh(box_mesh, 0.15, seed=5, with_pieces=False, cache_dir=str(tmp_path))
    assert no_pieces.piece_vertices is None and no_pieces.weld_elements is None
    assert len(list(tmp_path.glob("*.npz"))) == 2, "with_pieces must be part of the key"
    assert not list(tmp_path.glob("*.tmp")), "temporary files must not be left behind"


def test_cached_helper_builds_once(tmp_path):
    calls = []

    def build():
        calls.append(1)
        return {"a": np.arange(3)}

    key = (b"bytes", "text", 1, 2.5, True)
    assert np.array_equal(cached(str(tmp_path), key, build)["a"], np.arange(3))
    assert np.array_equal(cached(str(tmp_path), key, build)["a"], np.arange(3))
    assert len(calls) == 1, "the second call must load from disk"
    assert cache_key((1,)) != cache_key(("1",)) != cache_key((b"1",)), "types must be keyed"


def test_weld_elements_are_valid(case):
    _, p = case
    weld = p.weld_elements
    owner = p.piece_vertex_element
    used = weld >= 0
    assert np.all(weld[used] < p.n_elements), "weld entries must be element indices"
    assert not np.any(weld == owner[:, None]), "a vertex must not weld to its own element"
    # Padding is trailing, and listed elements are as close as the owner (on the boundary).
    assert np.all(np.diff(used.astype(int), axis=1) <= 0), "-1 padding must come last"
    x = p.positions.astype(np.float64)
    v = p.piece_vertices.astype(np.float64)
    rows, cols = np.nonzero(used)
    gap = (np.linalg.norm(v[rows] - x[weld[rows, cols]], axis=1)
           - np.linalg.norm(v[rows] - x[owner[rows]], axis=1))
    assert np.all(np.abs(gap) < 1e-4), "welded elements must be equidistant from the vertex"
    # Every vertex of an interior (crack) face has the neighbour among its welds.
    inner = p.piece_triangle_neighbor >= 0
    for corner in range(3):
        vid = p.piece_triangles[inner, corner]
        nb = p.piece_triangle_neighbor[inner]
        full = np.all(weld[vid] >= 0, axis=1)  # a saturated row may have dropped it
        found = np.any(weld[vid] == nb[:, None], axis=1)
        assert np.all(found | full), "crack-face vertices must weld to the element across"


def test_lattice_closed_form():
    # A 3x3x3 lattice in a cube: cells are cubes, bonds join face neighbours only.
    a = 0.2
    mesh = trimesh.creation.box(extents=(3 * a, 3 * a, 3 * a))
    grid = np.stack(np.meshgrid(*[np.arange(3)] * 3, indexing="ij"), -1).reshape(-1, 3)
    p = packing_from_points((grid - 1) * a, mesh)
    assert np.allclose(p.volumes, a ** 3, rtol=1e-9), "lattice cells must be cubes of side a"
    assert p.n_bonds == 54, f"3x3x3 lattice has 54 face-adjacent pairs, got {p.n_bonds}"
    assert np.allclose(p.bond_area, a ** 2, rtol=1e-5), "square faces have area a^2"
    assert np.allclose(p.bond_polar_moment, a ** 4 / 6, rtol=1e-5), "square J = a^4/6"
    gaps = np.abs(grid[p.bonds[:, 0]] - grid[p.bonds[:, 1]]).sum(axis=1)
    assert np.all(gaps == 1), "only face neighbours are bonded"


def test_packing_from_points_matches_pack_mesh(box_mesh, box_packing):
    again = packing_from_points(box_packing.positions, box_mesh, with_pieces=False,
                                spacing=BOX_SPACING)
    assert np.array_equal(again.bonds, box_packing.bonds), "same generators, same bonds"
    assert np.array_equal(again.volumes, box_packing.volumes), "same generators, same volumes"
    assert np.array_equal(again.bond_area, box_packing.bond_area)


def test_errors():
    open_mesh = trimesh.creation.box()
    open_mesh = trimesh.Trimesh(open_mesh.vertices, open_mesh.faces[:-1], process=False)
    with pytest.raises(PackingError, match="not watertight"):
        pack_mesh(open_mesh, 0.1)
    box = trimesh.creation.box(extents=(1.0, 1.0, 1.0))
    with pytest.raises(PackingError, match="positive"):
        pack_mesh(box, 0.0)
    with pytest.raises(PackingError, match="smaller spacing"):
        pack_mesh(box, 5.0)
    with pytest.raises(PackingError, match="outside"):
        packing_from_points(np.array([[0.0, 0, 0], [2.0, 0, 0]]), box)
    assert issubclass(PackingError, ValueError)


def test_packing_dict_round_trip(sphere_packing):
    arrays = sphere_packing.to_arrays()
    assert isinstance(Packing.from_arrays(arrays), Packing)
    assert Packing.from_arrays(arrays).n_bonds == sphere_packing.n_bonds
