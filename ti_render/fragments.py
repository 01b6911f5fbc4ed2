"""Voronoi pieces bound to their elements: per-frame vertex positions and crack visibility.

Each piece vertex follows its element's pose; where cells meet, a vertex is averaged with
the poses of the neighbouring elements whose bond still holds (a per-vertex lookup of
its broken springs), so the intact object shows no seams and cracks open only at broken
bonds. Interior (crack) faces are drawn only once their bond has broken.
"""
import numpy as np
import taichi as ti

from ti_sim.fields import write_fields
from ti_sim.rigid import quat_rotate

HIDDEN, SURFACE, CRACK = 0, 1, 2  # triangle materials, as the rasterizer reads them
ALWAYS_CRACK = -2
"""Bond id of an interior face whose cells are not bonded (a sliver below the area cut)."""


def pair_bond_lookup(bonds: np.ndarray, n_elements: int):
    """Vectorised (i, j) -> bond id (or -1) for the bond list sorted by (i, j), i < j."""
    keys = bonds[:, 0].astype(np.int64) * n_elements + bonds[:, 1]

    def lookup(a, b):
        a, b = np.asarray(a, np.int64), np.asarray(b, np.int64)
        lo, hi = np.minimum(a, b), np.maximum(a, b)
        query = lo * n_elements + hi
        if len(keys) == 0:
            return np.full(query.shape, -1, np.int32)
        where = np.clip(np.searchsorted(keys, query), 0, len(keys) - 1)
        found = (a >= 0) & (b >= 0) & (keys[where] == query)
        return np.where(found, where, -1).astype(np.int32)
    return lookup


@ti.data_oriented
class FragmentMesh:
    """Render geometry of one object: rest vertices, bindings and triangles, posed from the
    fields of a ti_sim Model (rest_position), State (u, q, alive, bond_state) and DebrisPool."""

    def __init__(self, packing, model, state, debris=None, debris_triangles: int = 0):
        """debris_triangles: room for debris pieces drawn each frame after the fragments
        (instances of their parent's piece, written per frame; 0 when nothing crushes)."""
        if packing.piece_vertices is None:
            raise ValueError("the packing was built without render pieces")
        self.model, self.state, self.debris = model, state, debris
        verts = packing.piece_vertices.astype(np.float32)
        owner = packing.piece_vertex_element.astype(np.int32)
        tris = packing.piece_triangles.astype(np.int32)
        neighbor = packing.piece_triangle_neighbor.astype(np.int32)
        weld = packing.weld_elements.astype(np.int32)
        lookup = pair_bond_lookup(packing.bonds, packing.n_elements)
        weld_bond = lookup(np.repeat(owner[:, None], weld.shape[1], 1), weld)
        tri_owner = owner[tris[:, 0]]
        tri_bond = np.where(neighbor < 0, -1, lookup(tri_owner, neighbor))
        tri_bond = np.where((neighbor >= 0) & (tri_bond < 0), ALWAYS_CRACK, tri_bond).astype(np.int32)

        self.n_vertices, self.n_triangles = len(verts), len(tris)
        # debris slots follow the fragments in the same buffers: one draw call for both
        self.debris_triangles = debris_triangles
        self.capacity_vertices = self.n_vertices + 3 * debris_triangles
        self.capacity_triangles = self.n_triangles + debris_triangles
        self.rest_vertex = ti.Vector.field(3, ti.f32, self.n_vertices)
        self.vertex_element = ti.field(ti.i32, self.n_vertices)
        self.weld_element = ti.Vector.field(weld.shape[1], ti.i32, self.n_vertices)
        self.weld_bond = ti.Vector.field(weld.shape[1], ti.i32, self.n_vertices)
        self.vertices = ti.Vector.field(3, ti.f32, self.capacity_vertices)
        self.triangles = ti.Vector.field(3, ti.i32, self.capacity_triangles)
        self.triangle_bond = ti.field(ti.i32, self.n_triangles)
        self.triangle_material = ti.field(ti.i32, self.capacity_triangles)
        uploads = {"rest_vertex": verts, "vertex_element": owner, "weld_element": weld, "weld_bond": weld_bond,
                   "triangles": tris, "triangle_bond": tri_bond}  # debris triangles stay zero
        if debris_triangles:
            n = packing.n_elements
            self.piece_first_vertex = ti.field(ti.i32, n + 1)
            self.piece_first_triangle = ti.field(ti.i32, n + 1)
            self.piece_size = ti.field(ti.f32, n)  # m, cube root of the cell volume
            first = lambda owners: np.concatenate([[0], np.cumsum(np.bincount(owners, minlength=n))])  # noqa: E731
            uploads.update(piece_first_vertex=first(owner), piece_first_triangle=first(owner[tris[:, 0]]),
                           piece_size=np.cbrt(packing.volumes))
            self.debris_drawn = ti.field(ti.i32, ())
            self.debris_tri_count = ti.field(ti.i32, ())
            self.debris_slot = ti.field(ti.i32, debris.capacity)  # first triangle in the room, -1: not drawn
        write_fields(self, uploads, names=uploads)
        self.welds = weld.shape[1]
        self.update()

    @ti.func
    def pose_of(self, e, p):
        """Where the rest point p is carried by element e's current pose."""
        rest = self.model.rest_position[e]
        return rest + self.state.u[e] + quat_rotate(self.state.q[e], p - rest)

    @ti.kernel
    def update(self):
        """Vertex positions and triangle materials for the current state."""
        for v in range(self.n_vertices):
            p = self.rest_vertex[v]
            total = self.pose_of(self.vertex_element[v], p)
            count = 1.0
            for k in ti.static(range(self.welds)):
                other, bond = self.weld_element[v][k], self.weld_bond[v][k]
                if other >= 0 and bond >= 0:
                    if self.state.bond_state[bond] == 0:
                        total += self.pose_of(other, p)
                        count += 1.0
            self.vertices[v] = total / count
        for t in range(self.n_triangles):
            bond = self.triangle_bond[t]
            material = SURFACE
            if bond == ALWAYS_CRACK:
                material = CRACK
            elif bond >= 0:
                material = HIDDEN
                if self.state.bond_state[bond] != 0:
                    material = CRACK
            if not self.state.alive[self.vertex_element[self.triangles[t][0]]]:
                material = HIDDEN  # crushed: its mass is debris and dust now
            self.triangle_material[t] = material

    @ti.kernel
    def update_debris(self, eye: ti.math.vec3, focal_px: ti.f32):
        """Debris pieces as their parent's Voronoi piece scaled to the piece's size and turned
        by its orientation, written after the fragments. Rule: a piece whose projected size is
        under one pixel is skipped; pieces are taken in pool order until the room is used."""
        pool = self.debris
        for t in range(self.n_triangles, self.capacity_triangles):
            self.triangle_material[t] = HIDDEN
        for k in range(pool.live_count()):   # the triangles each piece needs, 0 when under a pixel
            e = pool.parent[k]
            pixels = pool.size[k] * focal_px / ti.max((pool.x[k] - eye).norm(), 1e-3)
            self.debris_slot[k] = 0
            if pixels >= 1.0:
                self.debris_slot[k] = self.piece_first_triangle[e + 1] - self.piece_first_triangle[e]
        self.debris_drawn[None] = 0
        self.debris_tri_count[None] = 0
        ti.loop_config(serialize=True)  # pool order, so the same pieces are drawn every run
        for k in range(pool.live_count()):
            need, used = self.debris_slot[k], self.debris_tri_count[None]
            self.debris_slot[k] = -1
            if need > 0 and used + need <= self.debris_triangles:
                self.debris_slot[k] = used
                self.debris_tri_count[None] = used + need
                self.debris_drawn[None] += 1
        for k in range(pool.live_count()):
            used = self.debris_slot[k]
            if used >= 0:
                e = pool.parent[k]
                first_t, last_t = self.piece_first_triangle[e], self.piece_first_triangle[e + 1]
                scale = pool.size[k] / self.piece_size[e]
                base_v = self.n_vertices + 3 * used
                centre = self.model.rest_position[e]
                for t in range(first_t, last_t):
                    slot = self.n_triangles + used + (t - first_t)
                    for c in ti.static(range(3)):
                        p = self.rest_vertex[self.triangles[t][c]]
                        vi = base_v + 3 * (t - first_t) + c
                        self.vertices[vi] = pool.x[k] + quat_rotate(pool.q[k], scale * (p - centre))
                        self.triangles[slot][c] = vi
                    self.triangle_material[slot] = SURFACE if self.triangle_bond[t] == -1 else CRACK
