"""Dust volume renderer: the DustGrid's density drawn over the opaque image, with light shafts.

Composites the DustGrid's density over the rasterizer's image in place, using the
rasterizer's depth buffer as the opaque depth.

Bricks. The grid is tiled into brick^3 blocks of cells. Every frame one kernel computes each
brick's max cell density (`brick_max`) and its *dilated* occupancy (`brick_occupied`): the
max over the brick's cells plus a one-cell ring, because the trilinear reconstruction of a
cell reaches up to the neighbouring cell centres. Bricks with max > threshold count as
non-empty (`bricks_nonempty`); their bounding box (dilated by one cell, clamped to the grid)
is the hull.

Hull marcher (method="hull"). Per pixel the view ray (exactly the rasterizer's: pixel
centre (i + 0.5) / W, (j + 0.5) / H, right * sx * tan_x + up * sy * tan_y + forward) is
intersected with the hull box and clipped to the opaque depth (raster.depth is the *view
depth along the forward axis*, so the ray parameter along the unit direction is
depth * |forward + ...|). Inside [t_enter, t_exit] a 3D DDA walks the bricks; each run of
consecutive occupied bricks is one segment, sampled with n = ceil(len / target_step) equal
steps of len / n (midpoint samples, or a deterministic hashed per-pixel offset with
jitter=True), so the samples always fit the segment exactly: no slice bands and no
aliasing where the dust meets geometry. Early ray termination when T < min_transmittance.
With config.downsample = S > 1 one ray per S x S pixels, filled in by depth
(ti_render/block_rays.py).

Slice baseline (method="slices"). `slices` view-aligned planes at fixed spacing across the
grid's bounding box in view depth, each sampled per pixel at its depth and composited back
to front with a hard depth test (a slice at or behind the opaque depth contributes nothing):
the Cullip-Neumann method, kept as the reference the hull marcher is measured against.
Same lighting.

Lighting (both methods). Single scattering from a directional key light (`light_dir` points
from the scene towards the light, as Rasterizer.set_light) with the dust's own shadowing:
each frame the light transmittance per cell (`light_transmittance`) is swept slice by slice
along the light's dominant axis from the lit face inwards (ti_render/key_light.py); samples
read it trilinearly. Henyey-Greenstein phase (normalised so that the isotropic phase is 1), plus
an ambient term. A sample segment of optical depth dtau = sigma_t * rho * ds adds
T * (1 - exp(-dtau)) * albedo * colour * (I * T_light * phase + ambient) and multiplies T by
exp(-dtau). The image is converted sRGB -> linear, composited as bg * T + L, and converted
back (color.SrgbCodec); pixels whose ray touches no dust are not written at all.

Spotlight (optional, render(..., spotlight=Spotlight)): light shafts from a spotlight's
perspective shadow map with PCF over bilinearly interpolated occlusion values (see
ti_render/spotlight.py), with the dust's self-shadowing towards the spot from a per-cell
march (`spot_transmittance`, like `light_transmittance` but towards a point).
"""

import dataclasses

import numpy as np
import taichi as ti

from ti_sim.grid_sample import trilinear

from .block_rays import BlockRays
from .color import SrgbCodec
from .key_light import KeyLightSweep
from .config import SUN_DIRECTION

f32, i32 = ti.f32, ti.i32
vec3 = ti.types.vector(3, f32)
ivec3 = ti.types.vector(3, i32)

INF_DEPTH = 1e30
BIG = 1e30


@dataclasses.dataclass(frozen=True)
class VolumeConfig:
    dust_color: tuple = (0.62, 0.57, 0.50)
    """Linear RGB albedo tint of the dust."""
    density_scale: float = 1.0
    """Multiplier on the grid density (kg/m^3) before rendering."""
    extinction: float = 2.0
    """Mass extinction coefficient sigma_t, m^2/kg (optical depth = sigma_t * rho * ds)."""
    albedo: float = 0.8
    g: float = 0.3
    """Henyey-Greenstein asymmetry parameter (0 isotropic, > 0 forward scattering)."""
    ambient: float = 0.35
    light_intensity: float = 1.8
    target_step: float = 1.0
    """Hull marcher step, in cells, when render() gets no `samples`. One cell (41 samples per
    diagonal on the wall's dust): display RMSE 1.5e-4 against 2048 samples, max 2.4/255,
    about a seventh of 8-bit quantisation noise (1/255/sqrt(12) = 1.1e-3); half a cell costs a
    third more for an invisible gain (bench accuracy)."""
    slices: int = 64
    """Slice count of the slice renderer when render() gets no `samples`."""
    threshold: float = 1e-6
    """A brick is empty when its max density (after density_scale) is at most this."""
    min_transmittance: float = 0.01
    """Early ray termination."""
    downsample: int = 1
    """Hull marcher only: one ray per downsample x downsample pixels (ti_render/block_rays.py);
    1 marches every pixel; the scenes use 2 (app/shot.py DUST_LOOK, chosen by bench render)."""
    upsample_tolerance: float = 0.05
    """Relative depth difference within which a block's ray sees a pixel's surface."""
    light_stride: int = 4
    """Slices each cell marches towards the key light before it reads the transmittance
    swept there (bilinearly): 1 is fastest but blurs the dust's self-shadow most; each
    interpolation smooths it, so larger strides are sharper and cost proportionally more."""


@ti.func
def _hash01(x: i32, y: i32, z: i32) -> f32:
    h = ti.cast(x * 73856093 ^ y * 19349663 ^ z * 83492791, ti.u32)
    h ^= h >> 16
    h *= ti.cast(0x7FEB352D, ti.u32)
    h ^= h >> 15
    h *= ti.cast(0x68E31DA5, ti.u32)
    h ^= h >> 16
    return ti.cast(h >> 8, f32) * (1.0 / 16777216.0)


@ti.func
def _inside(c, size):
    return c[0] >= 0 and c[1] >= 0 and c[2] >= 0 and c[0] < size[0] and c[1] < size[1] \
        and c[2] < size[2]


@ti.func
def _in_rect(rect, px, py):
    return rect[0] <= px <= rect[2] and rect[1] <= py <= rect[3]


@ti.func
def _ray_box(o, d, lo, hi):
    """Slab test; returns (t_near, t_far), empty when t_near >= t_far."""
    t0, t1 = -BIG, BIG
    for a in ti.static(range(3)):
        if ti.abs(d[a]) < 1e-12:
            if o[a] < lo[a] or o[a] > hi[a]:
                t0, t1 = BIG, -BIG
        else:
            inv = 1.0 / d[a]
            ta = (lo[a] - o[a]) * inv
            tb = (hi[a] - o[a]) * inv
            t0 = ti.max(t0, ti.min(ta, tb))
            t1 = ti.min(t1, ti.max(ta, tb))
    return t0, t1


@ti.data_oriented
class VolumeRenderer:
    """Dust renderer for one DustGrid at image resolution `res` (W, H).

    method: "hull" (brick hull marcher) or "slices" (view-aligned slice baseline).
    After render(): `transmittance` (W, H) per-pixel transmittance of the dust in front of
    the opaque depth, `radiance` (W, H) linear in-scattered light; counters
    `bricks_nonempty`, `pixels_marched`, `samples_taken` (0-D i32 fields, read with
    counters())."""

    def __init__(self, res, grid, brick: int = 8, method: str = "hull", config=None):
        if method not in ("hull", "slices"):
            raise ValueError(f"method must be 'hull' or 'slices', got {method!r}")
        self.res = (int(res[0]), int(res[1]))
        self.grid = grid
        self.brick = int(brick)
        self.method = method
        self.config = config if config is not None else VolumeConfig()
        self.h = float(grid.h)
        self.dims = tuple(int(d) for d in grid.dims)
        self.lower = tuple(float(x) for x in grid.lower)
        self.upper = tuple(self.lower[a] + self.dims[a] * self.h for a in range(3))
        self.nbricks = tuple(-(-d // self.brick) for d in self.dims)
        self.frame = 0
        w, h = self.res
        self.transmittance = ti.field(f32, (w, h))
        self.radiance = ti.Vector.field(3, f32, (w, h))
        self.downsample = int(self.config.downsample) if method == "hull" else 1
        if self.downsample < 1:
            raise ValueError(f"downsample must be a whole number >= 1, got {self.config.downsample!r}")
        self.blocks = BlockRays(self.res, self.downsample, self.config.upsample_tolerance) \
            if self.downsample > 1 else None
        self.brick_max = ti.field(f32, self.nbricks)
        self.brick_occupied = ti.field(i32, self.nbricks)
        self.key_light = KeyLightSweep(grid, self.config)
        self.light_transmittance = self.key_light.transmittance
        self.spot_transmittance = ti.field(f32, self.dims)   # dust's shadowing of the spot
        self._srgb = SrgbCodec()   # the composite works in linear RGB on the sRGB image
        self.hull_lo = ti.Vector.field(3, i32, ())   # brick index range of non-empty bricks
        self.hull_hi = ti.Vector.field(3, i32, ())
        self.bricks_nonempty = ti.field(i32, ())
        self.pixels_marched = ti.field(i32, ())
        self.samples_taken = ti.field(i32, ())

    # ---------------------------------------------------------------- helpers
    @ti.func
    def _lower(self):
        return vec3(ti.static(self.lower[0]), ti.static(self.lower[1]), ti.static(self.lower[2]))

    @ti.func
    def _upper(self):
        return vec3(ti.static(self.upper[0]), ti.static(self.upper[1]), ti.static(self.upper[2]))

    @ti.func
    def _density(self, p):
        return ti.static(self.config.density_scale) * self.grid.density_at(p)

    @ti.func
    def _light_at(self, p):
        """Trilinear light transmittance at p (clamped to the cell-centre samples)."""
        return self._cell_lerp(self.light_transmittance, p)

    @ti.func
    def _cell_lerp(self, field: ti.template(), p):
        """Trilinear value at p of a field of cell-centre samples on the dust grid."""
        g = (p - self._lower()) * ti.static(1.0 / self.h) - 0.5
        size = ivec3(ti.static(self.dims[0]), ti.static(self.dims[1]), ti.static(self.dims[2]))
        v, lo, hi = trilinear(field, -1, g, size)
        return v

    @ti.func
    def _phase(self, cos_theta):
        g = ti.static(self.config.g)
        denom = 1.0 + g * g - 2.0 * g * cos_theta
        return (1.0 - g * g) / (denom * ti.sqrt(denom))  # 4 pi * HG

    @ti.func
    def _source(self, p, phase, d, spot: ti.template()):
        """In-scattered radiance per unit opacity at p (linear RGB); d = unit view ray, phase =
        the key light's phase function along it (one value per ray)."""
        c = ti.static(self.config.dust_color)
        col = vec3(c[0], c[1], c[2])
        lit = ti.static(self.config.light_intensity) * self._light_at(p) * phase \
            + ti.static(self.config.ambient)
        if ti.static(not isinstance(spot, int)):
            vis = spot.visibility(p)
            if vis > 0.0:
                ls = (spot.position_at() - p).normalized()
                lit += spot.intensity_at() * vis * self._phase(d.dot(ls)) \
                    * self._cell_lerp(self.spot_transmittance, p)
        return ti.static(self.config.albedo) * lit * col

    # ---------------------------------------------------------------- per-frame grid passes
    @ti.kernel
    def _bricks(self):
        self.bricks_nonempty[None] = 0
        self.pixels_marched[None] = 0
        self.samples_taken[None] = 0
        self.hull_lo[None] = ivec3(1 << 30)
        self.hull_hi[None] = ivec3(-1)
        B = ti.static(self.brick)
        size = ivec3(ti.static(self.dims[0]), ti.static(self.dims[1]), ti.static(self.dims[2]))
        for b in ti.grouped(self.brick_max):
            own = 0.0
            ring = 0.0
            for o in ti.grouped(ti.ndrange(B + 2, B + 2, B + 2)):
                c = b * B + o - 1
                if _inside(c, size):
                    v = ti.static(self.config.density_scale) * self.grid.density[c]
                    ring = ti.max(ring, v)
                    if _inside(o - 1, ivec3(B)):
                        own = ti.max(own, v)
            self.brick_max[b] = own
            self.brick_occupied[b] = 1 if ring > ti.static(self.config.threshold) else 0
            if own > ti.static(self.config.threshold):
                ti.atomic_add(self.bricks_nonempty[None], 1)
                for a in ti.static(range(3)):
                    ti.atomic_min(self.hull_lo[None][a], b[a])
                    ti.atomic_max(self.hull_hi[None][a], b[a])

    @ti.kernel
    def _spot_light(self, spot: ti.template()):
        """Per-cell transmittance of the dust between each cell centre and the spotlight."""
        h = ti.static(self.h)
        sig = ti.static(self.config.extinction)
        for I in ti.grouped(self.spot_transmittance):
            p0 = self.grid._cell_centre(I)
            to = spot.position_at() - p0
            dist = to.norm()
            tau = 0.0
            if dist > 1e-6:
                l = to / dist
                t0, t1 = _ray_box(p0, l, self._lower(), self._upper())
                t1 = ti.min(t1, dist)
                n = ti.cast(ti.ceil(ti.max(t1, 0.0) / h), i32)
                ds = ti.max(t1, 0.0) / ti.max(n, 1)
                for k in range(n):
                    tau += self._density(p0 + l * ((k + 0.5) * ds)) * ds
            self.spot_transmittance[I] = ti.exp(-sig * tau)

    # ---------------------------------------------------------------- camera rays
    @ti.func
    def _ray(self, px, py, fwd, right, up, tan_x, tan_y):
        sx = (px + 0.5) / ti.static(self.res[0]) * 2.0 - 1.0
        sy = (py + 0.5) / ti.static(self.res[1]) * 2.0 - 1.0
        ray = fwd + right * (sx * tan_x) + up * (sy * tan_y)   # unit forward component
        ray_len = ray.norm()
        return ray / ray_len, ray_len

    @ti.func
    def _count_marched(self, samples):
        """Skipped-work counters: one more pixel marched, `samples` more samples taken."""
        ti.atomic_add(self.pixels_marched[None], 1)
        ti.atomic_add(self.samples_taken[None], samples)

    @ti.func
    def _composite(self, image: ti.template(), px, py, T, L):
        bg = self._srgb.decode(image[px, py])
        image[px, py] = self._srgb.encode(bg * T + L)

    @ti.func
    def _march_ray(self, eye, d, l, t_enter, t_exit, target, u, spot: ti.template()):
        """(T, L, samples) of the dust along eye + t d for t in [t_enter, t_exit] under the key
        light from l: a DDA over the bricks, each run of occupied bricks sampled in equal
        steps of at most `target` at offset u in (0, 1) of a step."""
        bw = ti.static(self.brick * self.h)
        sig = ti.static(self.config.extinction)
        t_min = ti.static(self.config.min_transmittance)
        nb = ivec3(ti.static(self.nbricks[0]), ti.static(self.nbricks[1]),
                   ti.static(self.nbricks[2]))
        T = 1.0
        L = vec3(0.0)
        count = 0
        phase = self._phase(d.dot(l))
        p = eye + d * (t_enter + 1e-5 * bw)
        cell = ti.math.clamp(ti.cast(ti.floor((p - self._lower()) / bw), i32), 0, nb - 1)
        step = ivec3(0)
        t_max = vec3(BIG)
        t_delta = vec3(BIG)
        for a in ti.static(range(3)):
            if d[a] > 1e-12:
                step[a] = 1
                t_max[a] = (self._lower()[a] + (cell[a] + 1) * bw - eye[a]) / d[a]
                t_delta[a] = bw / d[a]
            elif d[a] < -1e-12:
                step[a] = -1
                t_max[a] = (self._lower()[a] + cell[a] * bw - eye[a]) / d[a]
                t_delta[a] = -bw / d[a]
        t = t_enter
        run_start = -1.0
        force_last = False
        while True:
            t_next = ti.min(ti.min(t_max[0], t_max[1]), t_max[2])
            last = t_next >= t_exit or force_last
            if last:
                t_next = t_exit
            occ = self.brick_occupied[cell] != 0
            if occ and run_start < 0.0:
                run_start = t
            if run_start >= 0.0 and ((not occ) or last):
                seg_end = t_next if occ else t
                length = seg_end - run_start
                if length > 0.0:
                    n = ti.max(1, ti.cast(ti.ceil(length / target - 1e-4), i32))
                    ds = length / n
                    k = 0
                    while k < n and T >= t_min:
                        q = eye + d * (run_start + (k + u) * ds)
                        rho = self._density(q)
                        count += 1
                        if rho > 0.0:
                            a_ = 1.0 - ti.exp(-sig * rho * ds)
                            L += T * a_ * self._source(q, phase, d, spot)
                            T *= 1.0 - a_
                        k += 1
                run_start = -1.0
            if last or T < t_min:
                break
            # advance to the next brick
            t = t_next
            axis = 0
            if t_max[1] < t_max[axis]:
                axis = 1
            if t_max[2] < t_max[axis]:
                axis = 2
            cell[axis] += step[axis]
            t_max[axis] += t_delta[axis]
            if cell[axis] < 0 or cell[axis] >= nb[axis]:
                # left the brick grid before t_exit (round-off): last piece
                cell[axis] -= step[axis]
                force_last = True
        return T, L, count

    @ti.func
    def _hull_box(self):
        """The hull's box (lower, upper corner), m: the non-empty bricks dilated by a cell."""
        B = ti.static(self.brick)
        h = ti.static(self.h)
        box_lo = ti.max(self._lower() + (ti.cast(self.hull_lo[None] * B, f32) - 1.0) * h, self._lower())
        box_hi = ti.min(self._lower() + (ti.cast((self.hull_hi[None] + 1) * B, f32) + 1.0) * h, self._upper())
        return box_lo, box_hi

    @ti.func
    def _hull_rect(self, eye, fwd, right, up, tan_x, tan_y, margin):
        """Pixel box (x0, y0, x1, y1), bounds included, outside which no pixel's ray meets the
        hull's box, widened by `margin` pixels: the box of its projected corners, or the
        whole image when a corner is not in front of the eye."""
        box_lo, box_hi = self._hull_box()
        W, H = ti.static(self.res[0]), ti.static(self.res[1])
        lo_x, lo_y, hi_x, hi_y = 1e30, 1e30, -1e30, -1e30
        behind = False
        for k in ti.static(range(8)):
            c = vec3(box_hi[0] if k & 1 else box_lo[0], box_hi[1] if k & 2 else box_lo[1],
                     box_hi[2] if k & 4 else box_lo[2]) - eye
            z = c.dot(fwd)
            if z <= 1e-3:
                behind = True
            else:   # pixel i's centre is at screen coordinate (i + 0.5) / W * 2 - 1
                x = (0.5 + 0.5 * c.dot(right) / (z * tan_x)) * W - 0.5
                y = (0.5 + 0.5 * c.dot(up) / (z * tan_y)) * H - 0.5
                lo_x, hi_x = ti.min(lo_x, x), ti.max(hi_x, x)
                lo_y, hi_y = ti.min(lo_y, y), ti.max(hi_y, y)
        rect = ti.Vector([0, 0, W - 1, H - 1])
        if not behind:   # clamped in float first: a corner near the eye plane lies far off screen
            rect = ti.Vector([ti.cast(ti.max(lo_x - margin, -1.0), i32), ti.cast(ti.max(lo_y - margin, -1.0), i32),
                              ti.cast(ti.min(hi_x + margin, W + 1.0), i32),
                              ti.cast(ti.min(hi_y + margin, H + 1.0), i32)])
        return rect

    @ti.func
    def _hull_span(self, eye, d, ray_len, z):
        """[t_enter, t_exit] of the ray in the hull's box, clipped at opaque view depth z."""
        box_lo, box_hi = self._hull_box()
        t_enter, t_exit = _ray_box(eye, d, box_lo, box_hi)
        t_enter = ti.max(t_enter, 0.0)
        if z < 0.5 * INF_DEPTH:
            t_exit = ti.min(t_exit, z * ray_len)
        return t_enter, t_exit

    @ti.func
    def _trace(self, x, y, z, d, ray_len, eye, l, target, jitter, frame, spot: ti.template()):
        """(T, L, marched) of ray d (through pixel or block x, y) up to view depth z; marched
        is whether it met the hull (its samples are counted)."""
        T, L, marched = 1.0, vec3(0.0), False
        t_enter, t_exit = self._hull_span(eye, d, ray_len, z)
        if t_enter < t_exit:
            u = 0.5
            if jitter != 0:
                u = _hash01(x, y, frame)
            count = 0
            T, L, count = self._march_ray(eye, d, l, t_enter, t_exit, target, u, spot)
            self._count_marched(count)
            marched = True
        return T, L, marched

    @ti.func
    def _march_pixel(self, image: ti.template(), px, py, z, d, ray_len, eye, l, target, jitter, frame,
                     spot: ti.template()):
        """March pixel (px, py)'s own ray to its depth z, composite it, keep T and L."""
        T, L, marched = self._trace(px, py, z, d, ray_len, eye, l, target, jitter, frame, spot)
        if marched:
            self._composite(image, px, py, T, L)
        self.transmittance[px, py] = T
        self.radiance[px, py] = L

    @ti.kernel
    def _march_hull(self, image: ti.template(), depth: ti.template(), eye: vec3, fwd: vec3,
                    right: vec3, up: vec3, tan_x: f32, tan_y: f32, l: vec3, target: f32,
                    jitter: i32, frame: i32, spot: ti.template()):
        S = ti.static(self.downsample)
        if ti.static(S == 1):
            for px, py in self.transmittance:
                d, ray_len = self._ray(px, py, fwd, right, up, tan_x, tan_y)
                self._march_pixel(image, px, py, depth[px, py], d, ray_len, eye, l, target, jitter, frame, spot)
        else:   # ti_render/block_rays.py
            b = self.blocks
            # Outside `rect` every ray, a pixel's or the four block rays' it would blend, misses
            # the hull (the margin holds a block and round-off): no dust, nothing to test.
            rect = self._hull_rect(eye, fwd, right, up, tan_x, tan_y, 2.0 * S + 2.0)
            for bx, by in b.depth:
                b.depth[bx, by] = b.nearest_depth(depth, bx, by, INF_DEPTH)
            b.silhouette_count[None] = 0
            for px, py in self.transmittance:
                if _in_rect(rect, px, py) and b.on_silhouette(depth, px, py):
                    b.silhouette[ti.atomic_add(b.silhouette_count[None], 1)] = ti.Vector([px, py])
            # one march per block and per silhouette pixel: one copy of the marcher in the
            # kernel, so it compiles once
            nbx = ti.static(b.shape[0])
            blocks = ti.static(b.shape[0] * b.shape[1])
            for r in range(blocks + b.silhouette_count[None]):
                x, y, z = r % nbx, r // nbx, INF_DEPTH
                cx, cy = b.centre(x, y)
                if r < blocks:
                    z = b.depth[x, y]
                else:
                    x, y = b.silhouette[r - blocks][0], b.silhouette[r - blocks][1]
                    z, cx, cy = depth[x, y], ti.cast(x, f32), ti.cast(y, f32)
                d, ray_len = self._ray(cx, cy, fwd, right, up, tan_x, tan_y)
                T, L, marched = self._trace(x, y, z, d, ray_len, eye, l, target, jitter, frame, spot)
                if r < blocks:
                    b.transmittance[x, y] = T
                    b.radiance[x, y] = L
                else:
                    if marched:
                        self._composite(image, x, y, T, L)
                    self.transmittance[x, y] = T
                    self.radiance[x, y] = L
            for px, py in self.transmittance:
                if not _in_rect(rect, px, py):
                    self.transmittance[px, py] = 1.0
                    self.radiance[px, py] = vec3(0.0)
                elif not b.on_silhouette(depth, px, py):
                    T, L = b.blend(px, py)
                    self.transmittance[px, py] = T
                    self.radiance[px, py] = L
                    if T < 1.0 or L.norm_sqr() > 0.0:
                        self._composite(image, px, py, T, L)

    @ti.kernel
    def _march_slices(self, image: ti.template(), depth: ti.template(), eye: vec3, fwd: vec3,
                      right: vec3, up: vec3, tan_x: f32, tan_y: f32, l: vec3, n: i32,
                      z0: f32, z1: f32, spot: ti.template()):
        sig = ti.static(self.config.extinction)
        dz = (z1 - z0) / n
        lo = self._lower()
        hi = self._upper()
        for px, py in self.transmittance:
            d, ray_len = self._ray(px, py, fwd, right, up, tan_x, tan_y)
            ray = d * ray_len
            phase = self._phase(d.dot(l))
            zo = depth[px, py]
            T = 1.0
            L = vec3(0.0)
            count = 0
            for j in range(n):
                k = n - 1 - j                        # back to front
                z = z0 + (k + 0.5) * dz
                if z < zo and z > 0.0:              # hard depth test
                    q = eye + ray * z
                    if q[0] >= lo[0] and q[1] >= lo[1] and q[2] >= lo[2] and \
                            q[0] <= hi[0] and q[1] <= hi[1] and q[2] <= hi[2]:
                        count += 1
                        rho = self._density(q)
                        if rho > 0.0:
                            a_ = 1.0 - ti.exp(-sig * rho * dz * ray_len)
                            L = L * (1.0 - a_) + a_ * self._source(q, phase, d, spot)
                            T *= 1.0 - a_
            if count > 0:
                self._count_marched(count)
                self._composite(image, px, py, T, L)
            self.transmittance[px, py] = T
            self.radiance[px, py] = L

    @ti.kernel
    def _clear(self):
        for px, py in self.transmittance:
            self.transmittance[px, py] = 1.0
            self.radiance[px, py] = vec3(0.0)

    # ---------------------------------------------------------------- host API
    def counters(self) -> dict:
        return {"bricks_nonempty": int(self.bricks_nonempty[None]),
                "pixels_marched": int(self.pixels_marched[None]),
                "samples_taken": int(self.samples_taken[None])}

    def grid_diagonal(self) -> float:
        return float(np.linalg.norm(np.subtract(self.upper, self.lower)))

    def render(self, camera, raster, samples=None, light_dir=SUN_DIRECTION, jitter=False,
               spotlight=None):
        """Composite the dust over raster.image in place (raster.depth = opaque view depth).

        samples: hull: samples per grid diagonal (target step = diagonal / samples; default
        config.target_step cells); slices: the slice count (default config.slices).
        light_dir points towards the key light. jitter: hashed per-pixel sample offset
        (deterministic per frame) instead of midpoints (hull only).
        spotlight: optional ti_render.spotlight.Spotlight whose shadow map is already
        rendered (Spotlight.render_shadow); each sample then adds its single scattering
        albedo * colour * I_spot * visibility(p) * HG(view ray . direction to the spot)
        * T_spot(p), T_spot = the dust's own transmittance towards the spot position
        (per cell, `spot_transmittance`). Without it the image is bit-identical to before
        (the spot code is compiled out)."""
        if tuple(raster.image.shape) != self.res:
            raise ValueError(f"raster resolution {raster.image.shape} != {self.res}")
        self.frame += 1
        self._bricks()
        eye, fwd, right, up = camera.basis()
        tan_y = float(camera.tan_half_fov())
        tan_x = tan_y * self.res[0] / self.res[1]
        l = np.asarray(light_dir, np.float64)
        l = (l / np.linalg.norm(l)).astype(np.float32)
        if int(self.bricks_nonempty[None]) == 0:
            self._clear()
            return
        self.key_light.sweep(l)
        spot = 0 if spotlight is None else spotlight
        if spotlight is not None:
            self._spot_light(spotlight)
        args = (raster.image, raster.depth, vec3(*eye), vec3(*fwd), vec3(*right), vec3(*up),
                tan_x, tan_y, vec3(*l))
        if self.method == "hull":
            if samples is None:
                target = self.config.target_step * self.h
            else:
                target = self.grid_diagonal() / max(1, int(samples))
            self._march_hull(*args, float(target), int(bool(jitter)), self.frame, spot)
        else:
            n = int(samples) if samples is not None else int(self.config.slices)
            corners = np.array([[self.lower[0] if i & 1 == 0 else self.upper[0],
                                 self.lower[1] if i & 2 == 0 else self.upper[1],
                                 self.lower[2] if i & 4 == 0 else self.upper[2]]
                                for i in range(8)])
            zs = (corners - eye.astype(np.float64)) @ fwd.astype(np.float64)
            z0 = max(float(zs.min()), 1e-3)
            z1 = float(zs.max())
            if z1 <= z0:
                self._clear()
                return
            self._march_slices(*args, max(1, n), z0, z1, spot)
