"""Block rays: the dust marched at one ray per S x S pixels, and the pixels filled from them.

Each block's ray passes through the block's centre and stops at the nearest opaque depth in
the block. A pixel blends the four block rays around it bilinearly when all of their depths
are within `tolerance` (relative) of its own; otherwise it lies on a silhouette, and the
volume renderer marches the pixel's own ray instead, so dust never crosses an edge.
"""
import taichi as ti

f32, i32 = ti.f32, ti.i32
vec3 = ti.types.vector(3, f32)

FAR = 1e6
"""Depths beyond this (the background's INF_DEPTH) compare as equal."""


@ti.data_oriented
class BlockRays:
    def __init__(self, res, factor: int, tolerance: float):
        w, h = res
        self.res, self.factor, self.tolerance = (int(w), int(h)), int(factor), float(tolerance)
        self.shape = (-(-w // self.factor), -(-h // self.factor))
        self.depth = ti.field(f32, self.shape)          # the depth each block's ray stops at
        self.transmittance = ti.field(f32, self.shape)
        self.radiance = ti.Vector.field(3, f32, self.shape)
        self.silhouette = ti.Vector.field(2, i32, w * h)   # pixels that march their own ray
        self.silhouette_count = ti.field(i32, ())

    @ti.func
    def nearest_depth(self, depth: ti.template(), bx, by, far):
        """The nearest opaque view depth among block (bx, by)'s pixels (`far` if none)."""
        S = ti.static(self.factor)
        z = far
        for i, j in ti.ndrange(S, S):
            if S * bx + i < ti.static(self.res[0]) and S * by + j < ti.static(self.res[1]):
                z = ti.min(z, depth[S * bx + i, S * by + j])
        return z

    @ti.func
    def centre(self, bx, by):
        """Block (bx, by)'s centre in pixel coordinates (pixel i spans [i - 0.5, i + 0.5])."""
        S = ti.static(self.factor)
        return S * bx + 0.5 * (S - 1), S * by + 0.5 * (S - 1)

    @ti.func
    def _footprint(self, px, py):
        """The lower-left of the four blocks around pixel (px, py) and the bilinear weights."""
        S = ti.static(self.factor)
        fx = (px + 0.5) / S - 0.5
        fy = (py + 0.5) / S - 0.5
        x0 = ti.math.clamp(ti.cast(ti.floor(fx), i32), 0, ti.static(self.shape[0] - 1))
        y0 = ti.math.clamp(ti.cast(ti.floor(fy), i32), 0, ti.static(self.shape[1] - 1))
        return x0, y0, ti.math.clamp(fx - x0, 0.0, 1.0), ti.math.clamp(fy - y0, 0.0, 1.0)

    @ti.func
    def _block(self, x0, y0, c):
        return ti.min(x0 + c % 2, ti.static(self.shape[0] - 1)), ti.min(y0 + c // 2, ti.static(self.shape[1] - 1))

    @ti.func
    def on_silhouette(self, depth: ti.template(), px, py):
        """Whether a block ray around pixel (px, py) stopped at a depth other than its own."""
        x0, y0, ax, ay = self._footprint(px, py)
        near = ti.min(depth[px, py], FAR)
        worst = 0.0
        for c in ti.static(range(4)):
            bx, by = self._block(x0, y0, c)
            worst = ti.max(worst, ti.abs(ti.min(self.depth[bx, by], FAR) - near) / ti.max(near, 1e-3))
        return worst > ti.static(self.tolerance)

    @ti.func
    def blend(self, px, py):
        """(T, L) of pixel (px, py): the four block rays around it, bilinearly."""
        x0, y0, ax, ay = self._footprint(px, py)
        T, L = 0.0, vec3(0.0)
        for c in ti.static(range(4)):
            bx, by = self._block(x0, y0, c)
            w = (ax if c % 2 else 1.0 - ax) * (ay if c // 2 else 1.0 - ay)
            T += w * self.transmittance[bx, by]
            L += w * self.radiance[bx, by]
        return T, L
