"""Spotlight with a perspective shadow map, for light shafts in the dust and shadows on surfaces.

The light sits at `position` and points along `direction`. Its shadow map is a perspective
depth map (square, `shadow_res`^2 texels) whose half field of view is the outer cone angle
cone_deg + softness_deg (plus a small margin). Texel (i, j) stores the smallest *light view
depth* z = (x - position) . forward of any opaque surface covering its centre.

Depth pass: `render_shadow(vertices, triangles, tri_material, n_triangles, spheres)` takes
the same field set as Rasterizer.render (material 0 = skip) and draws it with the scene's one
triangle rasterizer (triangles.TriangleRaster, MODE_SPOT): the light is a perspective view
(the camera's projection and near clipping at `near`), both windings are drawn (shadows come
from both sides), 1/z is interpolated linearly in screen space (perspective-correct) and the
depth is stored with atomic_min on the float bits (positive floats order like their bits).
Its work queue holds QUEUE_MAP_FILLS full-map coverings plus one tile per triangle; triangles
past it are skipped and counted in `triangles_skipped` (`items_queued`, `items_written` and
`queue_capacity` say how full it was). Spheres (render_shadow's `spheres`, or
`add_spheres(center, radius, n)` after it) are drawn analytically: the rays of the texels
inside each ball's footprint are intersected with it (balls of radius > 0 only). The map's
tile depth ranges (shadowmap.ShadowTiles) are brought up to date after each.

Surfaces (`@ti.func irradiance(p, normal)`): I * max(n . l, 0) * visibility at p lifted
along the normal by 1.5 texels; the rasterizer adds it, so fragments' shadows on the ground
and on each other come from the same map as the shafts in the dust.

Visibility (`@ti.func visibility(p)` in [0, 1]) = cone(p) * lit(p):
* cone: 1 inside the cone angle, 0 beyond cone + softness, smoothstep in the cosine between.
* lit: percentage-closer filtering with interpolated occlusion values: 3x3 taps at offsets
  {-s, 0, s} texels (s = pcf_spread), each tap the bilinear interpolation of the four nearest
  texels' binary comparisons (z_ref - depth_bias <= stored). Across a straight shadow edge the
  lit fraction is the average of three unit-texel linear ramps shifted by s, so it rises from
  0 to 1 over 2 s + 1 texels; for s >= 1 its 10-90 % width is (2 s + 0.4) texels
  (`edge_width_texels()`), i.e. (2 s + 0.4) * 2 z tan(fov/2) / shadow_res metres at light
  depth z (`edge_width_world(z)`). No shadow-map aliasing: the occlusion varies continuously.
No distance attenuation (the intensity is the radiance scale at any distance).
"""

import math

import numpy as np
import taichi as ti

from ti_sim.fields import HostValues

from .shadowmap import ShadowTiles, box_union
from .triangles import MODE_SPOT, TILE, TriangleRaster, perspective_poly

f32, i32 = ti.f32, ti.i32
vec3 = ti.types.vector(3, f32)

FAR = 1e30
QUEUE_MAP_FILLS = 8
"""The work queue holds tiles for this many full-map coverings (plus one per triangle): a
shattered object's pieces overlap in the light's view. Triangles past it are skipped and
counted in `triangles_skipped`."""


def _unit(v):
    v = np.asarray(v, np.float64)
    n = np.linalg.norm(v)
    if n == 0.0:
        raise ValueError("zero vector")
    return v / n


@ti.data_oriented
class Spotlight:
    def __init__(self, position, direction, cone_deg=25.0, softness_deg=5.0, intensity=3.0,
                 shadow_res=512, depth_bias=0.02, pcf_spread=1.0, near=0.05, max_spheres=16):
        """max_spheres: the most balls `add_spheres` / render_shadow's `spheres` draw (the
        first that many of the fields given; a scene passes its projectile capacity)."""
        if not 0.0 < cone_deg < 89.0 or softness_deg < 0.0:
            raise ValueError("need 0 < cone_deg < 89 and softness_deg >= 0")
        self.shadow_res = int(shadow_res)
        self.near = float(near)
        n = self.shadow_res
        self.depth_bits = ti.field(i32, (n, n))
        self._tiles = ShadowTiles(n)
        self._triangles = None   # the depth pass, sized by the first render_shadow
        self.max_spheres = int(max_spheres)
        self._sphere_index = ti.field(i32, max(1, self.max_spheres))       # the balls in use
        self._sphere_box = ti.Vector.field(4, i32, max(1, self.max_spheres))  # their texels
        self._spheres_box = ti.Vector.field(4, i32, ())                      # the box of them all
        self._spheres_used = ti.field(i32, ())
        self._pos = ti.Vector.field(3, f32, ())
        self._fwd = ti.Vector.field(3, f32, ())
        self._right = ti.Vector.field(3, f32, ())
        self._up = ti.Vector.field(3, f32, ())
        self._params = ti.field(f32, 8)  # tan_half, cos_inner, cos_outer, I, bias, spread
        self._settings = HostValues(self, ("_pos", "_fwd", "_right", "_up", "_params"))
        self.set(position, direction, cone_deg, softness_deg, intensity, depth_bias, pcf_spread)
        self._clear()
        self._tiles.update(self.depth_bits)

    @classmethod
    def of(cls, spot, max_spheres=16):
        """The Spotlight a config.Spot describes."""
        return cls(spot.position, np.subtract(spot.target, spot.position), cone_deg=spot.cone_deg,
                   softness_deg=spot.softness_deg, intensity=spot.intensity,
                   shadow_res=spot.shadow_res, max_spheres=max_spheres)

    # ------------------------------------------------------------------ host API
    def set(self, position=None, direction=None, cone_deg=None, softness_deg=None,
            intensity=None, depth_bias=None, pcf_spread=None):
        """Update any parameter (no recompile). Re-render the shadow map after moving it."""
        if position is not None:
            self.position = np.asarray(position, np.float64)
        if direction is not None:
            self.direction = _unit(direction)
        for name, val in (("cone_deg", cone_deg), ("softness_deg", softness_deg),
                          ("intensity", intensity), ("depth_bias", depth_bias),
                          ("pcf_spread", pcf_spread)):
            if val is not None:
                setattr(self, name, float(val))
        f = self.direction
        helper = np.array([0.0, 1.0, 0.0]) if abs(f[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        r = _unit(np.cross(f, helper))
        u = np.cross(r, f)
        outer = min(self.cone_deg + self.softness_deg, 89.0)
        self.tan_half = math.tan(math.radians(min(outer * 1.02 + 0.5, 89.0)))
        p = [self.tan_half, math.cos(math.radians(self.cone_deg)), math.cos(math.radians(outer)),
             self.intensity, self.depth_bias, self.pcf_spread, 0.0, 0.0]
        self._settings.set(_pos=self.position, _fwd=f, _right=r, _up=u, _params=p)

    def edge_width_texels(self) -> float:
        """10-90 % width of the PCF lit fraction across a straight edge, in texels."""
        s = self.pcf_spread
        if s >= 1.0:
            return 2.0 * s + 0.4
        # s < 1: overlapping ramps; evaluate numerically
        x = np.linspace(-3.0, 3.0 + 2 * s, 20001)
        f = sum(np.clip(x - o, 0.0, 1.0) for o in (-s, 0.0, s)) / 3.0
        return float(x[np.argmax(f >= 0.9)] - x[np.argmax(f >= 0.1)])

    def texel_size(self, z: float) -> float:
        """World size of one shadow-map texel at light view depth z."""
        return 2.0 * z * self.tan_half / self.shadow_res

    def edge_width_world(self, z: float) -> float:
        return self.edge_width_texels() * self.texel_size(z)

    def render_shadow(self, vertices, triangles, tri_material, n_triangles, spheres=None):
        """Clear and rasterize the opaque triangles (material != 0) into the shadow map, and
        the balls of `spheres` (center, radius, count fields, as add_spheres takes) if given."""
        self._clear()
        n = int(max(0, min(int(n_triangles), triangles.shape[0])))
        self._ensure_capacity(triangles.shape[0])
        if n > 0:
            self._triangles.rasterize(self, vertices, triangles, tri_material, n, MODE_SPOT,
                                      retry=False)
        else:
            self._triangles.skipped[None] = 0
        if spheres is not None:
            self._add_spheres(*spheres)
        self._tiles.update(self.depth_bits)

    @property
    def triangles_skipped(self):
        """Triangles the last render_shadow had no queue room for (a 0-D field)."""
        return self._triangles.skipped

    @property
    def items_queued(self):
        """Tiles the last render_shadow asked for (bounded just above queue_capacity)."""
        return self._triangles.reserved

    @property
    def items_written(self):
        """End of the queued tiles that fit."""
        return self._triangles.written

    @property
    def queue_capacity(self):
        return self._triangles.queue_capacity

    def add_spheres(self, center, radius, n_spheres):
        """Draw the first n_spheres balls (those of radius > 0) into the map as it is."""
        if self._add_spheres(center, radius, n_spheres):
            self._tiles.update(self.depth_bits)

    def _add_spheres(self, center, radius, n_spheres) -> bool:
        n = int(max(0, min(int(n_spheres), center.shape[0], self.max_spheres)))
        if n > 0:
            self._spheres(center, radius, n)
        return n > 0

    def depth_map(self) -> np.ndarray:
        """Stored light view depth per texel (FAR where empty)."""
        return self.depth_bits.to_numpy().view(np.float32).copy()

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _clear(self):
        for I in ti.grouped(self.depth_bits):
            self.depth_bits[I] = ti.bit_cast(ti.f32(FAR), i32)

    @ti.func
    def _to_map(self, p):
        """(texel x, texel y, light view depth z) of world point p."""
        q = self._to_view(p)
        s = self._view_to_screen(vec3(q.x, q.y, ti.max(q.z, 1e-12)))
        return vec3(s.x, s.y, q.z)

    def _ensure_capacity(self, n):
        if self._triangles is None or self._triangles.max_triangles < n:
            tiles = (-(-self.shadow_res // TILE)) ** 2
            self._triangles = TriangleRaster(n, QUEUE_MAP_FILLS * tiles + n)

    # --------------------------------------------------- TriangleRaster's target
    @ti.func
    def _to_view(self, p):
        """Light view space: (right, up, forward) components of p - position."""
        d = p - self._pos[None]
        return vec3(d.dot(self._right[None]), d.dot(self._up[None]), d.dot(self._fwd[None]))

    @ti.func
    def _view_to_screen(self, q):
        """Texel x, y and 1/z of light view-space point q (z > 0)."""
        k = 0.5 / (q.z * self._params[0])
        res = ti.static(float(self.shadow_res))
        return vec3((0.5 + q.x * k) * res, (0.5 + q.y * k) * res, 1.0 / q.z)

    @ti.func
    def _near(self):
        return ti.static(self.near)

    def _pass_res(self, mode):
        return (self.shadow_res, self.shadow_res)

    @ti.func
    def _project(self, vertices, triangles, t, mode: ti.template()):
        tri = triangles[t]
        return perspective_poly(self, vertices[tri[0]], vertices[tri[1]], vertices[tri[2]])

    @ti.func
    def _store(self, px, py, w, t, mode: ti.template()):
        ti.atomic_min(self.depth_bits[px, py], ti.bit_cast(1.0 / w, i32))

    @ti.func
    def _footprint(self, center, r):
        """Texel bounds (x0, y0, x1, y1) of the sphere at `center` with radius r > 0 (the
        whole map when the light is inside or beside it): along each map axis the rays that
        touch it lie between the two tangents from the light in the plane of that axis and
        forward, at angles theta_c -/+ asin(r / d) (plus a texel for rounding)."""
        q = self._to_view(center)
        res = ti.static(self.shadow_res)
        box = ti.Vector([0, 0, res - 1, res - 1])
        for a in ti.static(range(2)):
            d = ti.sqrt(q[a] * q[a] + q.z * q.z)
            if d > r * 1.001 and q.z > 0.0:
                half = ti.asin(r / d)
                centre = ti.atan2(q[a], q.z)
                if ti.abs(centre) + half < 1.5:  # both tangents in front: finite slopes
                    lo = ti.tan(centre - half) / self._params[0]
                    hi = ti.tan(centre + half) / self._params[0]
                    # texel i's ray has slope ((i + 0.5) / res * 2 - 1) * tan_half
                    first = ti.cast(ti.floor((lo + 1.0) * 0.5 * res - 0.5), i32) - 1
                    last = ti.cast(ti.ceil((hi + 1.0) * 0.5 * res - 0.5), i32) + 1
                    box[a] = ti.max(ti.min(first, res), 0)
                    box[a + 2] = ti.min(ti.max(last, -1), res - 1)
        return box

    @ti.kernel
    def _spheres(self, center: ti.template(), radius: ti.template(), n: i32):
        # The balls in use (radius > 0) are listed first with their texel bounds, so only the
        # texels of the box that holds them all are visited, each testing the balls whose
        # bounds hold it.
        ti.loop_config(serialize=True)
        for _ in range(1):
            used = 0
            union = ti.Vector([self.shadow_res, self.shadow_res, -1, -1])  # empty
            for k in range(n):
                if radius[k] > 0.0:
                    box = self._footprint(center[k], radius[k])
                    self._sphere_index[used] = k
                    self._sphere_box[used] = box
                    used += 1
                    union = box_union(union, box)
            self._spheres_used[None] = used
            self._spheres_box[None] = union
        res = ti.static(float(self.shadow_res))
        for i, j in ti.ndrange((self._spheres_box[None][0], self._spheres_box[None][2] + 1),
                               (self._spheres_box[None][1], self._spheres_box[None][3] + 1)):
            best = ti.bit_cast(self.depth_bits[i, j], f32)
            for u in range(self._spheres_used[None]):
                box = self._sphere_box[u]
                if box[0] <= i <= box[2] and box[1] <= j <= box[3]:
                    k = self._sphere_index[u]
                    sx = ((i + 0.5) / res * 2.0 - 1.0) * self._params[0]
                    sy = ((j + 0.5) / res * 2.0 - 1.0) * self._params[0]
                    ray = self._fwd[None] + self._right[None] * sx + self._up[None] * sy
                    dn = ray.normalized()
                    oc = self._pos[None] - center[k]
                    bq = oc.dot(dn)
                    cq = oc.dot(oc) - radius[k] * radius[k]
                    disc = bq * bq - cq
                    if disc >= 0.0:
                        s = ti.sqrt(disc)
                        t = -bq - s
                        if t < 0.0:
                            t = -bq + s
                        if t > 0.0:
                            best = ti.min(best, t * dn.dot(self._fwd[None]))
            self.depth_bits[i, j] = ti.bit_cast(best, i32)

    # ------------------------------------------------------------------ lookup
    @ti.func
    def position_at(self):
        return self._pos[None]

    @ti.func
    def intensity_at(self):
        return self._params[3]

    @ti.func
    def irradiance(self, p, normal):
        """Direct light on a surface at p with unit normal `normal`: I * max(n . l, 0) *
        visibility, looked up from p lifted along the normal by 1.5 texels (no acne)."""
        to = self._pos[None] - p
        dist = to.norm()
        out = 0.0
        if dist > 1e-6:
            n_dot_l = normal.dot(to / dist)
            if n_dot_l > 0.0:
                z = ti.max(-to.dot(self._fwd[None]), 1e-6)
                texel = 2.0 * z * self._params[0] / ti.static(float(self.shadow_res))
                out = self._params[3] * n_dot_l * self.visibility(p + normal * (1.5 * texel))
        return out

    @ti.func
    def visibility(self, p):
        """Cone falloff times PCF occlusion at world point p, in [0, 1]."""
        d = p - self._pos[None]
        dist = d.norm()
        out = 0.0
        if dist > 1e-6:
            cos_a = d.dot(self._fwd[None]) / dist
            ci = self._params[1]
            co = self._params[2]
            cone = 0.0
            if cos_a >= ci:
                cone = 1.0
            elif cos_a > co:
                x = (cos_a - co) / ti.max(ci - co, 1e-12)
                cone = x * x * (3.0 - 2.0 * x)
            if cone > 0.0:
                q = self._to_map(p)
                ref = q.z - self._params[4]
                s = self._params[5]
                out = cone * self._tiles.pcf(self.depth_bits, q.x, q.y, s, ref)
        return out
