"""The one triangle rasterizer of every depth pass (TriangleRaster): the camera's nearest depth
and triangle id and the key light's shadow map (raster.Rasterizer) and a spotlight's shadow map
(spotlight.Spotlight), with near-plane clipping for perspective views (perspective_poly)."""

import taichi as ti

# Work is split into (triangle, screen tile) items and each item into one
# thread per tile row, so a triangle's cost is spread over threads however
# large it is on screen. The row's pixels are an unrolled static loop: runtime
# pixel loops inside a thread stopped after a few iterations on Vulkan/lavapipe.
TILE = 8
# Tile origins are packed as x + y * ORIGIN_STRIDE into one int32.
ORIGIN_STRIDE = 65536

MODE_SHADOW = 0  # orthographic light-space depth into the key light's shadow map
MODE_DEPTH = 1   # the camera's nearest (depth, triangle id) via one 64-bit atomic_min
MODE_SPOT = 3    # perspective light depth into a Spotlight's shadow map, both windings


@ti.func
def _edge_setup(ax, ay, bx, by):
    """The edge a->b as the pixel test evaluates it: (lx, ly, dx, dy, sign, top_left), its
    endpoints in a canonical order (the lower x, then y, first), their differences, the sign
    that undoes the swap, and whether the edge passes the top-left fill rule.

    The two triangles sharing an edge see it with opposite direction; ordering the endpoints
    first makes their edge values exact negatives of each other, so a pixel on the shared
    edge is never claimed by both or by neither. The setup is per triangle, the test
    (`_edge_at`) per pixel."""
    swap = (ax > bx) | ((ax == bx) & (ay > by))
    lx = ti.select(swap, bx, ax)
    ly = ti.select(swap, by, ay)
    hx = ti.select(swap, ax, bx)
    hy = ti.select(swap, ay, by)
    return lx, ly, hx - lx, hy - ly, ti.select(swap, -1.0, 1.0), _is_top_left(ax, ay, bx, by)


@ti.func
def _edge_at(edge, px, py):
    """The edge function of an `_edge_setup` edge at pixel point (px, py)."""
    lx, ly, dx, dy, sign, _ = edge
    return sign * (dx * (py - ly) - dy * (px - lx))


@ti.func
def _is_top_left(ax, ay, bx, by):
    """Top-left fill rule for a counter-clockwise triangle in y-up pixels.

    Interior lies left of a->b: a downward edge is a left edge, a leftward
    horizontal edge is a top edge. Exactly one direction of any edge passes.
    """
    dx = bx - ax
    dy = by - ay
    return (dy < 0.0) | ((dy == 0.0) & (dx < 0.0))


@ti.func
def _covers(e, top_left):
    return (e > 0.0) | ((e == 0.0) & top_left)


@ti.func
def _clip_near(inside, outside, near):
    s = (near - inside.z) / (outside.z - inside.z)
    q = inside + s * (outside - inside)
    q.z = near
    return q


@ti.func
def perspective_poly(view: ti.template(), p0, p1, p2):
    """Triangle p0 p1 p2 seen from a perspective `view` (its `_to_view(p)` gives view-space
    x, y and depth z, `_view_to_screen(q)` pixel x, y and 1/z, `_near()` the near plane):
    returns (poly, n_sub), the up to two screen triangles (x, y, 1/z) of poly rows 0-2 and
    3-5 that remain after clipping at the near plane (one triangle can become a quad)."""
    poly = ti.Matrix.zero(ti.f32, 6, 3)
    n_sub = 0
    qs = [view._to_view(p0), view._to_view(p1), view._to_view(p2)]
    near = view._near()
    ins = [qs[0].z >= near, qs[1].z >= near, qs[2].z >= near]
    n_in = ti.cast(ins[0], ti.i32) + ti.cast(ins[1], ti.i32) + ti.cast(ins[2], ti.i32)
    if n_in == 3:
        s0, s1, s2 = view._view_to_screen(qs[0]), view._view_to_screen(qs[1]), \
            view._view_to_screen(qs[2])
        for k in ti.static(range(3)):
            poly[0, k], poly[1, k], poly[2, k] = s0[k], s1[k], s2[k]
        n_sub = 1
    elif n_in > 0:
        # Rotate so the clipped pattern starts at vertex a; keeps winding.
        for r in ti.static(range(3)):
            a, b, c = qs[r], qs[(r + 1) % 3], qs[(r + 2) % 3]
            ia, ib, ic = ins[r], ins[(r + 1) % 3], ins[(r + 2) % 3]
            if n_in == 1 and ia:
                sa = view._view_to_screen(a)
                sab = view._view_to_screen(_clip_near(a, b, near))
                sac = view._view_to_screen(_clip_near(a, c, near))
                for k in ti.static(range(3)):
                    poly[0, k], poly[1, k], poly[2, k] = sa[k], sab[k], sac[k]
                n_sub = 1
            if n_in == 2 and ia and ib and not ic:
                sa = view._view_to_screen(a)
                sb = view._view_to_screen(b)
                sbc = view._view_to_screen(_clip_near(b, c, near))
                sac = view._view_to_screen(_clip_near(a, c, near))
                for k in ti.static(range(3)):
                    poly[0, k], poly[1, k], poly[2, k] = sa[k], sb[k], sbc[k]
                    poly[3, k], poly[4, k], poly[5, k] = sa[k], sbc[k], sac[k]
                n_sub = 2
    return poly, n_sub


@ti.data_oriented
class TriangleRaster:
    """The triangle rasterizer of every depth and id pass: the camera's depth and triangle
    ids and the key light's shadow map (Rasterizer), and a spotlight's shadow map (Spotlight).

    A pass draws into a `target` (a ti.template argument) that says, for its `mode`, how
    big its image is (`_pass_res(mode)`: a Python (width, height)), where triangle t lands
    (`@ti.func _project(vertices, triangles, t, mode)` -> (poly, n_sub) as perspective_poly
    returns), and what a covered pixel stores (`@ti.func _store(px, py, w, t, mode)`, w the
    interpolated third coordinate). Triangles are counter-clockwise on screen when front
    facing; back faces are culled except in MODE_SPOT, which draws both windings. Coverage
    is the top-left rule at pixel centres, so triangles sharing an edge never both or
    neither claim a pixel on it.

    A binning pass queues one work item per (triangle, TILE x TILE tile of its bounding
    box); one thread per tile row tests its pixels unrolled. When the queue is full, the
    triangles that did not fit are drawn in further rounds (`rasterize(..., retry=True)`),
    or skipped and counted in `skipped` (retry=False). Counters (0-D fields): `reserved`
    (items asked for, bounded near the capacity), `written` (end of the items that fit),
    `skipped` (triangles deferred or skipped in the last round), `drawn` (triangles binned
    by MODE_DEPTH passes since the caller last cleared it)."""

    def __init__(self, max_triangles, queue_capacity):
        self.max_triangles = int(max_triangles)
        self.queue_capacity = int(queue_capacity)
        self._item_triangle = ti.field(ti.i32, shape=self.queue_capacity)
        self._item_origin = ti.field(ti.i32, shape=self.queue_capacity)
        self.reserved = ti.field(ti.i32, shape=())
        self.written = ti.field(ti.i32, shape=())
        self.skipped = ti.field(ti.i32, shape=())
        self.drawn = ti.field(ti.i32, shape=())
        # Per-triangle setup computed while binning, read by every pixel thread.
        self._tri_poly = ti.Vector.field(3, ti.f32, shape=(self.max_triangles, 6))
        self._tri_mask = ti.field(ti.i32, shape=self.max_triangles)
        self._tri_bbox = ti.Vector.field(4, ti.i32, shape=self.max_triangles)
        self._deferred_in = ti.field(ti.i32, shape=self.max_triangles)
        self._deferred_out = ti.field(ti.i32, shape=self.max_triangles)

    def rasterize(self, target, vertices, triangles, tri_material, n_triangles, mode, retry=True):
        """Bin + raster the triangles with material != 0 among the first n_triangles, in
        rounds until every one fit in the work queue (retry), or in one round."""
        n_candidates = n_triangles
        first_round = 1
        while n_candidates > 0:
            self._bin(target, vertices, triangles, tri_material, n_candidates, first_round, mode)
            self.raster(target, mode)
            deferred = int(self.skipped[None])
            if deferred == 0 or not retry:
                return
            self._take_deferred(deferred)
            n_candidates = deferred
            first_round = 0

    @ti.func
    def _setup(self, target: ti.template(), vertices, triangles, t, mode: ti.template()):
        """Project triangle t; returns (mask, poly, bbox).

        poly rows 0-2 and 3-5 are up to two screen triangles (x, y, w) -- near
        clipping can turn one triangle into a quad; mask bit s says whether
        sub-triangle s is drawn; bbox is the clamped pixel range (x0,y0,x1,y1).
        """
        poly, n_sub = target._project(vertices, triangles, t, mode)
        dim_x = ti.static(target._pass_res(mode)[0])
        dim_y = ti.static(target._pass_res(mode)[1])
        mask = 0
        lo_x, lo_y, hi_x, hi_y = 1e30, 1e30, -1e30, -1e30
        for s in ti.static(range(2)):
            if s < n_sub:
                r0, r1, r2 = 3 * s, 3 * s + 1, 3 * s + 2
                area = (poly[r1, 0] - poly[r0, 0]) * (poly[r2, 1] - poly[r0, 1]) - \
                       (poly[r1, 1] - poly[r0, 1]) * (poly[r2, 0] - poly[r0, 0])
                if ti.static(mode == MODE_SPOT):
                    # Shadows come from both sides of a surface: a clockwise triangle is
                    # drawn with its winding turned.
                    if area < 0.0:
                        for k in ti.static(range(3)):
                            poly[r1, k], poly[r2, k] = poly[r2, k], poly[r1, k]
                        area = -area
                # Back faces (clockwise on screen) are culled here; in the key light's pass that
                # keeps the faces towards the light (right x up = -forward), which is exact for
                # closed pieces: a light ray enters every solid through a face towards it.
                if area > 0.0:
                    mask |= 1 << s
                    for r in ti.static(range(3)):
                        lo_x = ti.min(lo_x, poly[r0 + r, 0])
                        hi_x = ti.max(hi_x, poly[r0 + r, 0])
                        lo_y = ti.min(lo_y, poly[r0 + r, 1])
                        hi_y = ti.max(hi_y, poly[r0 + r, 1])
        # Pixel i is a candidate when its centre i + 0.5 lies inside the bound;
        # clamp in float first so huge near-plane coordinates cannot overflow int32.
        x0 = ti.cast(ti.ceil(ti.min(ti.max(lo_x - 0.5, -1.0), dim_x + 1.0)), ti.i32)
        y0 = ti.cast(ti.ceil(ti.min(ti.max(lo_y - 0.5, -1.0), dim_y + 1.0)), ti.i32)
        x1 = ti.cast(ti.floor(ti.min(ti.max(hi_x - 0.5, -1.0), dim_x + 1.0)), ti.i32)
        y1 = ti.cast(ti.floor(ti.min(ti.max(hi_y - 0.5, -1.0), dim_y + 1.0)), ti.i32)
        bbox = ti.Vector([ti.max(x0, 0), ti.max(y0, 0), ti.min(x1, dim_x - 1), ti.min(y1, dim_y - 1)])
        return mask, poly, bbox

    @ti.kernel
    def _bin(self, target: ti.template(), vertices: ti.template(), triangles: ti.template(),
             tri_material: ti.template(), n_candidates: ti.i32, first_round: ti.i32,
             mode: ti.template()):
        self.reserved[None] = 0
        self.written[None] = 0
        self.skipped[None] = 0
        for k in range(n_candidates):
            t = k
            if first_round == 0:
                t = self._deferred_in[k]
            if tri_material[t] != 0:
                mask, poly, bbox = self._setup(target, vertices, triangles, t, mode)
                if mask != 0 and bbox[0] <= bbox[2] and bbox[1] <= bbox[3]:
                    # only a triangle with items is read back, and only its drawn halves
                    for half in ti.static(range(2)):
                        if (mask >> half) & 1:
                            for r in ti.static(range(3 * half, 3 * half + 3)):
                                self._tri_poly[t, r] = ti.Vector([poly[r, 0], poly[r, 1], poly[r, 2]])
                    self._tri_mask[t] = mask
                    self._tri_bbox[t] = bbox
                    n_x = (bbox[2] - bbox[0]) // TILE + 1
                    n_y = (bbox[3] - bbox[1]) // TILE + 1
                    n = n_x * n_y
                    slot = self.queue_capacity
                    if self.reserved[None] <= self.queue_capacity:  # keeps the counter bounded
                        slot = ti.atomic_add(self.reserved[None], n)
                    if slot + n <= self.queue_capacity:
                        for j in range(n):
                            ox = bbox[0] + (j % n_x) * TILE
                            oy = bbox[1] + (j // n_x) * TILE
                            self._item_triangle[slot + j] = t
                            self._item_origin[slot + j] = ox + oy * ORIGIN_STRIDE
                        # Successful reservations form the prefix [0, written).
                        ti.atomic_max(self.written[None], slot + n)
                        if ti.static(mode == MODE_DEPTH):
                            ti.atomic_add(self.drawn[None], 1)
                    else:
                        # Queue full: retry this triangle in another round (or skip it).
                        self._deferred_out[ti.atomic_add(self.skipped[None], 1)] = t

    @ti.kernel
    def _take_deferred(self, n: ti.i32):
        for k in range(n):
            self._deferred_in[k] = self._deferred_out[k]

    @ti.func
    def _raster_row(self, target: ti.template(), t, s: ti.template(), ox, px_last, py, mode: ti.template()):
        """Sub-triangle s of triangle t on pixels ox .. min(ox + TILE - 1, px_last) of row py."""
        a = self._tri_poly[t, 3 * s]
        b = self._tri_poly[t, 3 * s + 1]
        c = self._tri_poly[t, 3 * s + 2]
        # Each weight belongs to the vertex opposite its edge.
        edge_a = _edge_setup(b.x, b.y, c.x, c.y)
        edge_b = _edge_setup(c.x, c.y, a.x, a.y)
        edge_c = _edge_setup(a.x, a.y, b.x, b.y)
        fy = py + 0.5
        for dx in ti.static(range(TILE)):
            px = ox + dx
            if px <= px_last:
                fx = px + 0.5
                ea = _edge_at(edge_a, fx, fy)
                eb = _edge_at(edge_b, fx, fy)
                ec = _edge_at(edge_c, fx, fy)
                if _covers(ea, edge_a[5]) & _covers(eb, edge_b[5]) & _covers(ec, edge_c[5]):
                    total = ea + eb + ec
                    if total > 0.0:
                        w = (ea * a.z + eb * b.z + ec * c.z) / total
                        target._store(px, py, w, t, mode)

    @ti.kernel
    def raster(self, target: ti.template(), mode: ti.template()):
        """Draw the queued items into `target` (one thread per tile row, its pixels unrolled)."""
        for i, row in ti.ndrange(self.written[None], TILE):
            t = self._item_triangle[i]
            origin = self._item_origin[i]
            bbox = self._tri_bbox[t]
            ox = origin % ORIGIN_STRIDE
            py = origin // ORIGIN_STRIDE + row
            if py <= bbox[3]:
                mask = self._tri_mask[t]
                for s in ti.static(range(2)):
                    if (mask >> s) & 1:
                        self._raster_row(target, t, s, ox, bbox[2], py, mode)
