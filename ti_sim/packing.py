"""Element packing for the EDEM solver: fills a watertight mesh with spherical elements,
computes each element's Voronoi cell clipped to the mesh, the bonds across shared cell
faces and the render pieces (the mesh cut along those faces). Host-side numpy precompute."""
from __future__ import annotations

from dataclasses import dataclass, fields
from itertools import chain

import manifold3d
import numpy as np
import trimesh
from scipy.spatial import Voronoi, cKDTree

from .cache import cached

# Bump whenever the output of the pipeline changes, so stale cache files are not reused.
PACKING_VERSION = 1

_MAX_GRID_POINTS = 20_000_000
_WELD_SLOTS = 4


class PackingError(ValueError):
    """The mesh or the spacing cannot be packed; the message is one sentence for users."""


@dataclass(frozen=True, eq=False)
class Packing:
    positions: np.ndarray            # (N,3) float32 element centres (Voronoi generators), m
    radii: np.ndarray                # (N,) float32 half the distance to the nearest element
    volumes: np.ndarray              # (N,) float64 clipped cell volume, m^3
    bonds: np.ndarray                # (B,2) int32, i<j, lexicographically sorted
    bond_area: np.ndarray            # (B,) float32 shared face area, m^2
    bond_centroid: np.ndarray        # (B,3) float32 shared face centroid, m
    bond_polar_moment: np.ndarray    # (B,) float32 J about the face centroid, m^4
    piece_vertices: np.ndarray | None = None          # (V,3) float32 rest positions
    piece_vertex_element: np.ndarray | None = None    # (V,) int32 owning element
    piece_triangles: np.ndarray | None = None         # (T,3) int32, outward (CCW) winding
    piece_triangle_neighbor: np.ndarray | None = None  # (T,) int32, -1 on the mesh surface
    weld_elements: np.ndarray | None = None           # (V,4) int32 other cells sharing the vertex

    @property
    def n_elements(self) -> int:
        return int(self.positions.shape[0])

    @property
    def n_bonds(self) -> int:
        return int(self.bonds.shape[0])

    def to_arrays(self) -> dict[str, np.ndarray]:
        """Named arrays for storage; fields that are None are left out."""
        return {f.name: getattr(self, f.name) for f in fields(self)
                if getattr(self, f.name) is not None}

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray]) -> "Packing":
        return cls(**{f.name: (np.asarray(arrays[f.name]) if f.name in arrays else None)
                      for f in fields(cls)})


# ----------------------------------------------------------------------------- mesh helpers

class _Solid:
    """The mesh as the pipeline needs it: float64 arrays, outward orientation, box flag,
    and a lazily built manifold for booleans."""

    def __init__(self, mesh: trimesh.Trimesh):
        if not isinstance(mesh, trimesh.Trimesh):
            raise PackingError(f"expected a trimesh.Trimesh, got {type(mesh).__name__}.")
        if len(mesh.faces) == 0:
            raise PackingError("the mesh has no faces, so there is no solid to fill.")
        if not mesh.is_watertight:
            edges = np.sort(np.asarray(mesh.edges), axis=1)
            _, counts = np.unique(edges, axis=0, return_counts=True)
            raise PackingError(
                f"the mesh is not watertight ({int(np.sum(counts != 2))} open or non-manifold "
                "edges), so its inside is undefined; close its holes before packing it.")
        self.vertices = np.asarray(mesh.vertices, dtype=np.float64)
        self.faces = np.asarray(mesh.faces, dtype=np.int64)
        tri = self.vertices[self.faces]
        volume = float(np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])).sum() / 6)
        if volume < 0:  # inside-out winding: flip so normals point outward
            self.faces = self.faces[:, ::-1].copy()
            tri = self.vertices[self.faces]
            volume = -volume
        self.bounds = np.array([self.vertices.min(0), self.vertices.max(0)])
        extent = self.bounds[1] - self.bounds[0]
        if volume <= 1e-12 * float(np.prod(np.maximum(extent, 1e-300))) or np.any(extent <= 0):
            raise PackingError("the mesh encloses no volume, so there is no solid to fill.")
        self.triangles = tri
        self.volume = volume
        self.area = float(0.5 * np.linalg.norm(
            np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum())
        box_volume = float(np.prod(extent))
        self.is_box = abs(volume - box_volume) <= 1e-9 * box_volume
        self._manifold = None

    @property
    def manifold(self) -> manifold3d.Manifold:
        if self._manifold is None:
            solid = manifold3d.Manifold(manifold3d.Mesh64(
                vert_properties=np.ascontiguousarray(self.vertices),
                tri_verts=np.ascontiguousarray(self.faces.astype(np.uint64))))
            if solid.status() != manifold3d.Error.NoError or solid.is_empty():
                raise PackingError(
                    f"the mesh could not be turned into a solid ({solid.status()}); "
                    "it may self-intersect or have duplicate faces.")
            self._manifold = solid
        return self._manifold

    def contains(self, points: np.ndarray) -> np.ndarray:
        points = np.asarray(points, dtype=np.float64)
        if self.is_box:
            lo, hi = self.bounds
            return np.all((points > lo) & (points < hi), axis=1)
        return _winding_numbers(points, self.triangles) > 0.5


def _winding_numbers(points: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    """Generalised winding number of each point (solid angle sum / 4 pi), chunked so the
    (points x triangles) work arrays stay around 16 MB."""
    winding = np.empty(len(points))
    chunk = max(1, 400_000 // max(1, len(triangles)))
    for start in range(0, len(points), chunk):
        p = points[start:start + chunk, None, :]
        a = triangles[None, :, 0] - p
        b = triangles[None, :, 1] - p
        c = triangles[None, :, 2] - p
        la, lb, lc = (np.linalg.norm(x, axis=2) for x in (a, b, c))
        det = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
        denom = (la * lb * lc + np.einsum("pfi,pfi->pf", a, b) * lc
                 + np.einsum("pfi,pfi->pf", b, c) * la + np.einsum("pfi,pfi->pf", c, a) * lb)
        winding[start:start + chunk] = np.arctan2(det, denom).sum(axis=1) / (2 * np.pi)
    return winding


def _balls_clear_of_surface(centres: np.ndarray, radii: np.ndarray, solid: _Solid) -> np.ndarray:
    """True where the ball (centre, radius) certainly misses every mesh triangle.
    Conservative: uses lower bounds on point-triangle distance (plane distance and
    bounding-sphere distance), which is enough to route a cell to the exact boolean path."""
    tri = solid.triangles
    centroid = tri.mean(axis=1)
    tri_radius = np.linalg.norm(tri - centroid[:, None, :], axis=2).max(axis=1)
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
    normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-300)
    tree = cKDTree(centroid)
    candidates = tree.query_ball_point(centres, radii + tri_radius.max())
    lengths = np.fromiter(map(len, candidates), dtype=np.int64, count=len(centres))
    owner = np.repeat(np.arange(len(centres)), lengths)
    face = np.fromiter(chain.from_iterable(candidates), dtype=np.int64, count=int(lengths.sum()))
    offset = centres[owner] - centroid[face]
    lower_bound = np.maximum(np.linalg.norm(offset, axis=1) - tri_radius[face],
                             np.abs(np.einsum("ij,ij->i", offset, normal[face])))
    touching = lower_bound <= radii[owner] * (1 + 1e-9)
    return np.bincount(owner[touching], minlength=len(centres)) == 0


# ----------------------------------------------------------------------------- geometry helpers

def _triangle_moments(p0, p1, p2):
    """Area, first moment and polar second moment (about the origin) of triangles whose
    vertices are given relative to that origin; also returns the (unnormalised) normal."""
    cross = np.cross(p1 - p0, p2 - p0)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    first = area[:, None] * (p0 + p1 + p2) / 3.0
    # Trace of the exact triangle second moment: A/6 (sum |v|^2 + sum_{i<j} v_i . v_j).
    second = area / 6.0 * (np.einsum("ij,ij->i", p0, p0) + np.einsum("ij,ij->i", p1, p1)
                           + np.einsum("ij,ij->i", p2, p2) + np.einsum("ij,ij->i", p0, p1)
                           + np.einsum("ij,ij->i", p1, p2) + np.einsum("ij,ij->i", p2, p0))
    return area, first, second, cross


def _perpendicular_basis(normal: np.ndarray):
    helper = np.zeros_like(normal)
    helper[np.arange(len(normal)), np.argmin(np.abs(normal), axis=1)] = 1.0
    u = np.cross(normal, helper)
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    return u, np.cross(normal, u)


def _far_generators(bounds: np.ndarray) -> np.ndarray:
    """Eight generators far outside the mesh so every real Voronoi cell is bounded; they are
    far enough that their cells never reach the mesh. Slightly skewed to avoid co-sphericity."""
    centre = bounds.mean(axis=0)
    half = 4.0 * float(np.linalg.norm(bounds[1] - bounds[0]))
    signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], float)
    skew = 1.0 + 0.0137 * np.arange(8)[:, None] * np.array([1.0, 0.61, 0.37])
    return centre + half * signs * skew


# ----------------------------------------------------------------------------- pipeline

def _clip_cell(cell_vertices: np.ndarray, solid: _Solid):
    hull = manifold3d.Manifold.hull_points(cell_vertices)
    if solid.is_box:
        lo, hi = solid.bounds
        cell_lo, cell_hi = cell_vertices.min(0), cell_vertices.max(0)
        for axis in range(3):
            if cell_lo[axis] < lo[axis]:
                normal = np.zeros(3); normal[axis] = 1.0
                hull = hull.trim_by_plane(tuple(normal), float(lo[axis]))
            if cell_hi[axis] > hi[axis]:
                normal = np.zeros(3); normal[axis] = -1.0
                hull = hull.trim_by_plane(tuple(normal), -float(hi[axis]))
    else:
        hull = hull ^ solid.manifold
    mesh = hull.to_mesh64()
    return (np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3],
            np.asarray(mesh.tri_verts, dtype=np.int64).reshape(-1, 3))


def _classify_faces(tri_pos, tri_owner, positions, neighbor_table, plane_tol):
    """Neighbour across each clipped-cell triangle: the Delaunay neighbour whose bisector
    plane holds all three vertices with the triangle facing it, else -1 (mesh surface)."""
    result = np.full(len(tri_owner), -1, dtype=np.int64)
    chunk = max(1, 2_000_000 // max(1, neighbor_table.shape[1]))
    for start in range(0, len(tri_owner), chunk):
        sl = slice(start, start + chunk)
        owner = tri_owner[sl]
        nbrs = neighbor_table[owner]                               # (T,K)
        valid = nbrs >= 0
        other = positions[np.where(valid, nbrs, 0)]                 # (T,K,3)
        axis = other - positions[owner][:, None, :]
        axis /= np.maximum(np.linalg.norm(axis, axis=2, keepdims=True), 1e-300)
        mid = 0.5 * (other + positions[owner][:, None, :])
        tri = tri_pos[sl]
        worst = np.zeros(nbrs.shape)
        for k in range(3):
            worst = np.maximum(worst, np.abs(np.einsum(
                "tkd,tkd->tk", tri[:, None, k, :] - mid, axis)))
        facing = np.einsum("td,tkd->tk", np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]),
                           axis) > 0
        worst[~(valid & facing)] = np.inf
        best = np.argmin(worst, axis=1)
        hit = worst[np.arange(len(best)), best] <= plane_tol
        result[sl] = np.where(hit, nbrs[np.arange(len(best)), best], -1)
    return result


def _build(points: np.ndarray, solid: _Solid, spacing: float, with_pieces: bool) -> Packing:
    n = len(points)
    # Generators are the float32 positions handed out, so every output agrees with them.
    positions = np.asarray(points, dtype=np.float32).astype(np.float64)
    plane_tol = 1e-5 * spacing
    face_area_tol = 1e-4 * spacing ** 2

    vor = Voronoi(np.vstack([positions, _far_generators(solid.bounds)]))
    vor_vertices = vor.vertices
    ridge_points = vor.ridge_points.astype(np.int64)
    ridge_lengths = np.fromiter(map(len, vor.ridge_vertices), dtype=np.int64,
                                count=len(ridge_points))
    entry_vertex = np.fromiter(chain.from_iterable(vor.ridge_vertices), dtype=np.int64,
                               count=int(ridge_lengths.sum()))
    entry_ridge = np.repeat(np.arange(len(ridge_points)), ridge_lengths)
    side_a, side_b = ridge_points[:, 0], ridge_points[:, 1]

    # Every vertex of a real cell appears in one of its ridges; collect (cell, vertex) pairs.
    real_a, real_b = side_a[entry_ridge] < n, side_b[entry_ridge] < n
    cell_entry_cell = np.concatenate([side_a[entry_ridge][real_a], side_b[entry_ridge][real_b]])
    cell_entry_vertex = np.concatenate([entry_vertex[real_a], entry_vertex[real_b]])
    if np.any(cell_entry_vertex < 0):
        raise PackingError("the Voronoi diagram of the elements is degenerate; "
                           "try another seed or spacing.")

    if solid.is_box:
        lo, hi = solid.bounds
        vertex_outside = np.any((vor_vertices < lo) | (vor_vertices > hi), axis=1)
        outside_count = np.bincount(cell_entry_cell, weights=vertex_outside[cell_entry_vertex],
                                    minlength=n)
        interior = outside_count == 0
    else:
        reach = np.zeros(n)
        np.maximum.at(reach, cell_entry_cell,
                      np.linalg.norm(vor_vertices[cell_entry_vertex] - positions[cell_entry_cell],
                                     axis=1))
        interior = _balls_clear_of_surface(positions, reach, solid)

    # --- faces between two real cells, as polygons sorted counter-clockwise about a->b
    real_ridge = (side_a < n) & (side_b < n)
    ridge_ids = np.flatnonzero(real_ridge)
    keep = real_ridge[entry_ridge]
    poly_ridge = np.searchsorted(ridge_ids, entry_ridge[keep])     # 0..R-1 compact ids
    poly_vertex = entry_vertex[keep]
    ra, rb = side_a[ridge_ids], side_b[ridge_ids]
    n_ridges = len(ridge_ids)
    axis = positions[rb] - positions[ra]
    distance = np.linalg.norm(axis, axis=1)
    axis /= distance[:, None]
    midpoint = 0.5 * (positions[ra] + positions[rb])
    counts = np.bincount(poly_ridge, minlength=n_ridges)
    centre = np.stack([np.bincount(poly_ridge, vor_vertices[poly_vertex][:, d], n_ridges)
                       for d in range(3)], axis=1) / np.maximum(counts, 1)[:, None]
    u, v = _perpendicular_basis(axis)
    rel = vor_vertices[poly_vertex] - centre[poly_ridge]
    angle = np.arctan2(np.einsum("ij,ij->i", rel, v[poly_ridge]),
                       np.einsum("ij,ij->i", rel, u[poly_ridge]))
    order = np.lexsort((angle, poly_ridge))
    poly_ridge, poly_vertex = poly_ridge[order], poly_vertex[order]
    first = np.searchsorted(poly_ridge, np.arange(n_ridges))
    position_in_poly = np.arange(len(poly_ridge)) - first[poly_ridge]
    fan = (position_in_poly >= 1) & (position_in_poly <= counts[poly_ridge] - 2)
    fan_idx = np.flatnonzero(fan)
    fan_ridge = poly_ridge[fan_idx]
    fan_tris = np.stack([poly_vertex[first[fan_ridge]], poly_vertex[fan_idx],
                         poly_vertex[fan_idx + 1]], axis=1)
    mid_f = midpoint[fan_ridge]
    area_t, first_t, second_t, _ = _triangle_moments(
        vor_vertices[fan_tris[:, 0]] - mid_f, vor_vertices[fan_tris[:, 1]] - mid_f,
        vor_vertices[fan_tris[:, 2]] - mid_f)
    ridge_area = np.bincount(fan_ridge, area_t, n_ridges)
    ridge_first = np.stack([np.bincount(fan_ridge, first_t[:, d], n_ridges) for d in range(3)], 1)
    ridge_second = np.bincount(fan_ridge, second_t, n_ridges)

    volumes = np.zeros(n)
    # A cell inside the mesh is a union of pyramids from its generator to each face at
    # height d/2.
    pyramid = ridge_area * distance / 6.0
    volumes += np.bincount(ra, np.where(interior[ra], pyramid, 0.0), n)
    volumes += np.bincount(rb, np.where(interior[rb], pyramid, 0.0), n)

    # --- cells that reach the mesh surface: exact clipping with manifold
    boundary_cells = np.flatnonzero(~interior)
    clipped_vertices, clipped_tris, clipped_owner_v, clipped_owner_t = [], [], [], []
    vertex_offset = 0
    for cell in boundary_cells:
        region = vor.regions[vor.point_region[cell]]
        cell_v, cell_t = _clip_cell(vor_vertices[region], solid)
        clipped_vertices.append(cell_v)
        clipped_tris.append(cell_t + vertex_offset)
        clipped_owner_v.append(np.full(len(cell_v), cell, dtype=np.int64))
        clipped_owner_t.append(np.full(len(cell_t), cell, dtype=np.int64))
        vertex_offset += len(cell_v)
    if boundary_cells.size:
        bnd_vertices = np.concatenate(clipped_vertices)
        bnd_tris = np.concatenate(clipped_tris)
        bnd_vertex_owner = np.concatenate(clipped_owner_v)
        bnd_tri_owner = np.concatenate(clipped_owner_t)
    else:
        bnd_vertices = np.zeros((0, 3)); bnd_tris = np.zeros((0, 3), np.int64)
        bnd_vertex_owner = np.zeros(0, np.int64); bnd_tri_owner = np.zeros(0, np.int64)

    # Padded neighbour table (real neighbours only) for face classification.
    pair_from = np.concatenate([ra, rb])
    pair_to = np.concatenate([rb, ra])
    by_cell = np.argsort(pair_from, kind="stable")
    pair_from, pair_to = pair_from[by_cell], pair_to[by_cell]
    degree = np.bincount(pair_from, minlength=n)
    slot = np.arange(len(pair_from)) - np.searchsorted(pair_from, pair_from)
    neighbor_table = np.full((n, max(1, int(degree.max(initial=0)))), -1, dtype=np.int64)
    neighbor_table[pair_from, slot] = pair_to

    bnd_tri_pos = bnd_vertices[bnd_tris]
    bnd_neighbor = _classify_faces(bnd_tri_pos, bnd_tri_owner, positions, neighbor_table,
                                   plane_tol)
    gen = positions[bnd_tri_owner]
    volumes += np.bincount(bnd_tri_owner, np.einsum(
        "ij,ij->i", bnd_tri_pos[:, 0] - gen,
        np.cross(bnd_tri_pos[:, 1] - gen, bnd_tri_pos[:, 2] - gen)) / 6.0, n)

    # --- per-side face moments (relative to the pair midpoint), then average both sides
    on_face = bnd_neighbor >= 0
    b_owner, b_nbr = bnd_tri_owner[on_face], bnd_neighbor[on_face]
    b_mid = 0.5 * (positions[b_owner] + positions[b_nbr])
    b_pos = bnd_tri_pos[on_face]
    b_area, b_first, b_second, _ = _triangle_moments(b_pos[:, 0] - b_mid, b_pos[:, 1] - b_mid,
                                                     b_pos[:, 2] - b_mid)
    ia, ib = interior[ra], interior[rb]
    side_owner = np.concatenate([ra[ia], rb[ib], b_owner])
    side_other = np.concatenate([rb[ia], ra[ib], b_nbr])
    side_area = np.concatenate([ridge_area[ia], ridge_area[ib], b_area])
    side_first = np.concatenate([ridge_first[ia], ridge_first[ib], b_first])
    side_second = np.concatenate([ridge_second[ia], ridge_second[ib], b_second])

    directed_key = side_owner * n + side_other
    directed, directed_inv = np.unique(directed_key, return_inverse=True)
    lo_i = np.minimum(directed // n, directed % n)
    hi_i = np.maximum(directed // n, directed % n)
    pair_keys, pair_inv = np.unique(lo_i * n + hi_i, return_inverse=True)
    side_to_pair = pair_inv[directed_inv]
    n_pairs = len(pair_keys)
    sides_per_pair = np.bincount(pair_inv, minlength=n_pairs).astype(np.float64)
    pair_area = np.bincount(side_to_pair, side_area, n_pairs) / sides_per_pair
    pair_first = np.stack([np.bincount(side_to_pair, side_first[:, d], n_pairs)
                           for d in range(3)], 1) / sides_per_pair[:, None]
    pair_second = np.bincount(side_to_pair, side_second, n_pairs) / sides_per_pair

    bonded = pair_area > face_area_tol
    bond_i, bond_j = pair_keys[bonded] // n, pair_keys[bonded] % n
    bond_area = pair_area[bonded]
    bond_offset = pair_first[bonded] / bond_area[:, None]
    bond_centroid = 0.5 * (positions[bond_i] + positions[bond_j]) + bond_offset
    bond_polar = np.maximum(pair_second[bonded] - bond_area * np.einsum(
        "ij,ij->i", bond_offset, bond_offset), 0.0)

    nearest = cKDTree(positions).query(positions, k=2)[0][:, 1]
    result = dict(
        positions=positions.astype(np.float32),
        radii=(0.5 * nearest).astype(np.float32),
        volumes=volumes,
        bonds=np.stack([bond_i, bond_j], axis=1).astype(np.int32).reshape(-1, 2),
        bond_area=bond_area.astype(np.float32),
        bond_centroid=bond_centroid.astype(np.float32).reshape(-1, 3),
        bond_polar_moment=bond_polar.astype(np.float32),
    )
    if with_pieces:
        result.update(_assemble_pieces(
            positions, spacing, vor_vertices, ra, rb, interior, fan_ridge, fan_tris,
            bnd_vertices, bnd_tris, bnd_vertex_owner, bnd_tri_owner, bnd_neighbor))
    return Packing(**result)


def _assemble_pieces(positions, spacing, vor_vertices, ra, rb, interior, fan_ridge, fan_tris,
                     bnd_vertices, bnd_tris, bnd_vertex_owner, bnd_tri_owner, bnd_neighbor):
    n = len(positions)
    # Interior cells reuse the face fans: as built they face a->b, so b's copy is reversed.
    use_a, use_b = interior[ra[fan_ridge]], interior[rb[fan_ridge]]
    tri_owner = np.concatenate([ra[fan_ridge][use_a], rb[fan_ridge][use_b]])
    tri_neighbor = np.concatenate([rb[fan_ridge][use_a], ra[fan_ridge][use_b]])
    tri_voronoi = np.concatenate([fan_tris[use_a], fan_tris[use_b][:, ::-1]])
    # Each piece gets its own copy of a Voronoi vertex: unique (owner, vertex) pairs.
    n_vor = np.int64(len(vor_vertices))
    owner_vertex_key = tri_owner[:, None] * n_vor + tri_voronoi
    unique_keys, local = np.unique(owner_vertex_key.ravel(), return_inverse=True)
    inner_vertices = vor_vertices[unique_keys % n_vor]
    inner_owner = unique_keys // n_vor
    inner_tris = local.reshape(-1, 3)

    vertices = np.concatenate([inner_vertices, bnd_vertices])
    vertex_owner = np.concatenate([inner_owner, bnd_vertex_owner])
    tris = np.concatenate([inner_tris, bnd_tris + len(inner_vertices)])
    tri_owner = np.concatenate([tri_owner, bnd_tri_owner])
    tri_neighbor = np.concatenate([tri_neighbor, bnd_neighbor])

    # Store each piece contiguously, in element order.
    vertex_order = np.argsort(vertex_owner, kind="stable")
    new_index = np.empty_like(vertex_order)
    new_index[vertex_order] = np.arange(len(vertex_order))
    vertices, vertex_owner = vertices[vertex_order], vertex_owner[vertex_order]
    tri_order = np.argsort(tri_owner, kind="stable")
    tris = new_index[tris[tri_order]]
    tri_neighbor = tri_neighbor[tri_order]

    # Welds: other generators (nearly) as close to the vertex as its own generator.
    k = min(_WELD_SLOTS + 2, n)
    dist, idx = cKDTree(positions).query(vertices, k=k)
    own_dist = np.linalg.norm(vertices - positions[vertex_owner], axis=1)
    candidate = (idx != vertex_owner[:, None]) & (dist - own_dist[:, None] < 1e-5 * spacing)
    weld = np.full((len(vertices), _WELD_SLOTS), -1, dtype=np.int32)
    rank = np.cumsum(candidate, axis=1) - 1
    take = candidate & (rank < _WELD_SLOTS)
    rows = np.nonzero(take)[0]
    weld[rows, rank[take]] = idx[take]
    return dict(
        piece_vertices=vertices.astype(np.float32),
        piece_vertex_element=vertex_owner.astype(np.int32),
        piece_triangles=tris.astype(np.int32).reshape(-1, 3),
        piece_triangle_neighbor=tri_neighbor.astype(np.int32),
        weld_elements=weld,
    )


# ----------------------------------------------------------------------------- public API

def _jittered_grid(solid: _Solid, spacing: float, seed: int, jitter: float) -> np.ndarray:
    lo, hi = solid.bounds
    extent = hi - lo
    counts = np.maximum(1, np.floor(extent / spacing + 1e-6).astype(np.int64))
    total = int(np.prod(counts))
    if total > _MAX_GRID_POINTS:
        raise PackingError(f"spacing {spacing:g} would need {total:,} grid points for this "
                           "mesh; use a larger spacing.")
    # Centre the grid in the bounding box so the margins are equal on both sides.
    start = lo + 0.5 * (extent - (counts - 1) * spacing)
    axes = [start[d] + spacing * np.arange(counts[d]) for d in range(3)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)
    rng = np.random.default_rng(seed)
    grid = grid + rng.uniform(-jitter * spacing, jitter * spacing, size=grid.shape)
    return grid[solid.contains(grid)]


def lattice(shape, spacing, origin=(0.0, 0.0, 0.0)):
    """Cubic cells of edge `spacing` on a (nx, ny, nz) grid, bonded face to face, as a packing:
    face area spacing^2, polar moment of a square spacing^4 / 6, volume spacing^3 (closed-form
    geometry for tests and benchmarks)."""
    from types import SimpleNamespace
    nx, ny, nz = shape
    idx = np.arange(nx * ny * nz).reshape(shape)
    grid = np.stack(np.meshgrid(np.arange(nx), np.arange(ny), np.arange(nz), indexing="ij"), -1)
    pos = (grid.reshape(-1, 3) * spacing + np.asarray(origin)).astype(np.float32)
    pairs = []
    for axis in range(3):
        a = np.take(idx, range(shape[axis] - 1), axis=axis).ravel()
        b = np.take(idx, range(1, shape[axis]), axis=axis).ravel()
        pairs.append(np.stack([a, b], 1))
    bonds = np.concatenate(pairs).astype(np.int32)
    bonds = bonds[np.lexsort((bonds[:, 1], bonds[:, 0]))]
    nb = len(bonds)
    return SimpleNamespace(
        positions=pos, radii=np.full(len(pos), 0.5 * spacing, np.float32),
        volumes=np.full(len(pos), spacing ** 3), bonds=bonds,
        bond_area=np.full(nb, spacing ** 2, np.float32),
        bond_centroid=(0.5 * (pos[bonds[:, 0]] + pos[bonds[:, 1]])).astype(np.float32),
        bond_polar_moment=np.full(nb, spacing ** 4 / 6.0, np.float32))


def loose_spheres(positions, radius):
    """Unbonded elements of one radius (cells of the sphere's volume), as a packing: piles,
    collisions and other contact-only bodies."""
    from types import SimpleNamespace
    pos = np.asarray(positions, np.float32)
    return SimpleNamespace(
        positions=pos, radii=np.full(len(pos), radius, np.float32),
        volumes=np.full(len(pos), 4.0 / 3.0 * np.pi * radius ** 3), bonds=np.zeros((0, 2), np.int32),
        bond_area=np.zeros(0, np.float32), bond_centroid=np.zeros((0, 3), np.float32),
        bond_polar_moment=np.zeros(0, np.float32))


def pack_mesh(mesh: trimesh.Trimesh, spacing: float, seed: int = 0, jitter: float = 0.35,
              with_pieces: bool = True, cache_dir: str | None = None) -> Packing:
    """Fill `mesh` with elements on a jittered grid of step `spacing` (each point moved
    uniformly by up to +-jitter*spacing per axis with np.random.default_rng(seed)), keep
    the points inside, then build cells, bonds and (optionally) render pieces.
    Deterministic; cached in `cache_dir` as .npz when given."""
    spacing = float(spacing)
    if not np.isfinite(spacing) or spacing <= 0:
        raise PackingError(f"the spacing must be a positive length, got {spacing!r}.")
    jitter = float(jitter)
    if not 0.0 <= jitter < 0.5:
        raise PackingError(f"the jitter must be in [0, 0.5) so elements stay distinct, "
                           f"got {jitter!r}.")
    solid = _Solid(mesh)

    def build() -> dict[str, np.ndarray]:
        points = _jittered_grid(solid, spacing, seed, jitter)
        if len(points) < 2:
            raise PackingError(
                f"no two elements fit in the mesh at spacing {spacing:g} (smallest "
                f"bounding-box extent {float(np.min(solid.bounds[1] - solid.bounds[0])):g}); "
                "use a smaller spacing.")
        return _build(points, solid, spacing, with_pieces).to_arrays()

    key = ("ti_sim.packing", PACKING_VERSION, solid.vertices.tobytes(),
           np.asarray(mesh.faces, dtype=np.int64).tobytes(), spacing, int(seed), jitter,
           bool(with_pieces))
    return Packing.from_arrays(cached(cache_dir, key, build))


def packing_from_points(points: np.ndarray, mesh: trimesh.Trimesh,
                        with_pieces: bool = True, spacing: float | None = None) -> Packing:
    """Cells, bonds and pieces for given generator points, all strictly inside `mesh`.
    `spacing` scales the tolerances (face area, plane and weld distances); by default it
    is the median nearest-neighbour distance of the points."""
    points = np.asarray(points, dtype=np.float64)
    if points.ndim != 2 or points.shape[1] != 3 or len(points) < 2:
        raise PackingError("packing needs at least two generator points given as an (N,3) array.")
    solid = _Solid(mesh)
    outside = ~solid.contains(points)
    if np.any(outside):
        raise PackingError(f"{int(outside.sum())} of the {len(points)} generator points lie "
                           "outside the mesh.")
    nearest = cKDTree(points).query(points, k=2)[0][:, 1]
    if np.min(nearest) <= 0:
        raise PackingError("two generator points coincide, so their cells are undefined.")
    spacing = float(np.median(nearest)) if spacing is None else float(spacing)
    if not (np.isfinite(spacing) and spacing > 0):
        raise PackingError(f"the spacing must be a positive length, got {spacing!r}.")
    return _build(points, solid, spacing, with_pieces)
