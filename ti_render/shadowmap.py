"""Shadow-map lookups shared by the key light's map (raster) and the spotlight's map: the
bilinear depth comparison and the 3x3 percentage-closer filter over it (pcf_lit), the texel
box that holds several balls' footprints (box_union), and ShadowTiles, which skips the
filter's 36 comparisons where a tile's depth range decides them all. The spotlight uses the tiles: its map is looked up at every dust sample of the volume
pass, most of them far from a shadow edge. The key light does not: the camera's pixels are
looked up once each, and on the wall the tiles' upkeep (1 ms a frame for 1024^2 texels)
cost more than they saved (lit faces tilted towards the sun fall back to the filter)."""
import taichi as ti

TILE = 8
"""Side of the tiles whose depth range ShadowTiles keeps, texels: the 3x3 filter at the
default spreads (1-1.5 texels) reads 4-5 texels a side, so it meets at most 2x2 tiles."""
FAR_BITS_DEPTH = 3.0e38
"""Larger than any stored depth (empty texels hold 1e30)."""


@ti.func
def bilinear_lit(depth_bits: ti.template(), res: ti.template(), x, y, ref):
    """Lit fraction at texel coordinates (x, y) for a receiver at depth `ref`: the four
    surrounding depth comparisons (depths stored as float bits in int32) weighted bilinearly,
    so occlusion varies smoothly between texels instead of stepping. Outside the map is lit."""
    u = x - 0.5
    v = y - 0.5
    i0 = ti.cast(ti.floor(u), ti.i32)
    j0 = ti.cast(ti.floor(v), ti.i32)
    fu = u - i0
    fv = v - j0
    lit = 0.0
    for di, dj in ti.static(ti.ndrange(2, 2)):
        i = i0 + di
        j = j0 + dj
        visible = 1.0
        if 0 <= i < res and 0 <= j < res:
            visible = ti.select(ref <= ti.bit_cast(depth_bits[i, j], ti.f32), 1.0, 0.0)
        wu = fu if ti.static(di == 1) else 1.0 - fu
        wv = fv if ti.static(dj == 1) else 1.0 - fv
        lit += wu * wv * visible
    return lit


@ti.func
def pcf_lit(depth_bits: ti.template(), res: ti.template(), x, y, spread, ref):
    """Percentage-closer filtering: the mean of the nine bilinear comparisons at (x + a
    spread, y + b spread), a, b in {-1, 0, 1}, for a receiver at depth ref, in [0, 1]."""
    lit = 0.0
    for a, b in ti.static(ti.ndrange((-1, 2), (-1, 2))):
        lit += bilinear_lit(depth_bits, res, x + a * spread, y + b * spread, ref)
    return lit / 9.0


@ti.func
def box_union(a, b):
    """The smallest texel box (x0, y0, x1, y1), bounds included, holding boxes a and b (the
    ball passes of both maps visit only the box of all their balls; (res, res, -1, -1) is
    the empty box)."""
    return ti.Vector([ti.min(a[0], b[0]), ti.min(a[1], b[1]), ti.max(a[2], b[2]), ti.max(a[3], b[3])])


@ti.data_oriented
class ShadowTiles:
    """The nearest and farthest depth of each TILE x TILE tile of a res x res shadow map
    (`update(depth_bits)` after every change to the map), and the filtered lookup `pcf`."""

    def __init__(self, res: int):
        self.res = int(res)
        n = -(-self.res // TILE)
        self.near = ti.field(ti.f32, (n, n))
        self.far = ti.field(ti.f32, (n, n))

    @ti.kernel
    def update(self, depth_bits: ti.template()):
        for tx, ty in self.near:
            near, far = FAR_BITS_DEPTH, -FAR_BITS_DEPTH
            for a in range(TILE):
                for b in ti.static(range(TILE)):
                    i, j = tx * TILE + a, ty * TILE + b
                    if i < ti.static(self.res) and j < ti.static(self.res):
                        depth = ti.bit_cast(depth_bits[i, j], ti.f32)
                        near = ti.min(near, depth)
                        far = ti.max(far, depth)
            self.near[tx, ty] = near
            self.far[tx, ty] = far

    @ti.func
    def pcf(self, depth_bits: ti.template(), x, y, spread, ref):
        """pcf_lit(depth_bits, res, x, y, spread, ref); but when the texels its taps read lie
        in the map and within 2x2 tiles, and ref is nearer than the tiles' nearest depth
        (every comparison lit) or farther than their farthest (every one shadowed), the
        answer is 1 or 0 without reading a texel."""
        res = ti.static(self.res)
        # the texels the taps read: bilinear_lit at x - spread reads from floor(x - spread - 0.5)
        i_lo = ti.cast(ti.floor((x - spread) - 0.5), ti.i32)
        i_hi = ti.cast(ti.floor((x + spread) - 0.5), ti.i32) + 1
        j_lo = ti.cast(ti.floor((y - spread) - 0.5), ti.i32)
        j_hi = ti.cast(ti.floor((y + spread) - 0.5), ti.i32) + 1
        out = -1.0
        if i_lo >= 0 and j_lo >= 0 and i_hi < res and j_hi < res:
            tx0, tx1 = i_lo // TILE, i_hi // TILE
            ty0, ty1 = j_lo // TILE, j_hi // TILE
            if tx1 - tx0 <= 1 and ty1 - ty0 <= 1:
                near, far = FAR_BITS_DEPTH, -FAR_BITS_DEPTH
                for a, b in ti.static(ti.ndrange(2, 2)):
                    tx, ty = ti.min(tx0 + a, tx1), ti.min(ty0 + b, ty1)
                    near = ti.min(near, self.near[tx, ty])
                    far = ti.max(far, self.far[tx, ty])
                if ref <= near:
                    out = 1.0
                elif ref > far:
                    out = 0.0
        if out < 0.0:
            out = pcf_lit(depth_bits, res, x, y, spread, ref)
        return out
