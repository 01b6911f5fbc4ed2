"""Spotlight with a perspective shadow map, for light shafts in the dust and shadows on surfaces.

The light sits at `position` and points along `direction`. Its shadow map is a perspective
depth map (square, `shadow_res`^2 texels) whose half field of view is the outer cone angle
cone_deg + softness_deg (plus a small margin). Texel (i, j) stores the smallest *light view
depth* z = (x - position) . forward of any opaque surface covering its centre.

Rasterizer (own, depth only, read-only use of the scene's fields): `render_shadow(vertices,
triangles, tri_material, n_triangles)` takes the same field set as Rasterizer.render
(material 0 = skip). A setup pass projects each triangle and queues one work item per row
and 8 texels of its clamped bounding box; one thread per item tests its texels unrolled (no
atomics inside runtime loops: the Vulkan backend under lavapipe loses their writes). The
pixel-centre coverage test uses both windings (shadows come from both sides); 1/z is
interpolated linearly in screen space (perspective-correct) and the depth is stored with
atomic_min on the float bits (positive floats order like their bits). Triangles with a vertex
closer than `near` to the light plane are skipped (no near clipping; counted in
`triangles_skipped`). `add_spheres(center, radius, n)` adds analytic spheres by intersecting
every texel's ray with them (call it after render_shadow, which clears the map).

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

from .shadowmap import bilinear_lit

f32, i32 = ti.f32, ti.i32
vec3 = ti.types.vector(3, f32)

FAR = 1e30
CHUNK = 8
QUEUE_MAP_FILLS = 8
"""The work queue holds items for this many full-map coverings (plus 4 per triangle): a
shattered object's pieces overlap in the light's view. Triangles past it are skipped and
counted in `triangles_skipped`."""


def _unit(v):
    v = np.asarray(v, np.float64)
    n = np.linalg.norm(v)
    if n == 0.0:
        raise ValueError("zero vector")
    return v / n


@ti.func
def _edge(ax, ay, bx, by, px, py):
    return (bx - ax) * (py - ay) - (by - ay) * (px - ax)


@ti.data_oriented
class Spotlight:
    def __init__(self, position, direction, cone_deg=25.0, softness_deg=5.0, intensity=3.0,
                 shadow_res=512, depth_bias=0.02, pcf_spread=1.0, near=0.05):
        if not 0.0 < cone_deg < 89.0 or softness_deg < 0.0:
            raise ValueError("need 0 < cone_deg < 89 and softness_deg >= 0")
        self.shadow_res = int(shadow_res)
        self.near = float(near)
        n = self.shadow_res
        self.depth_bits = ti.field(i32, (n, n))
        self.triangles_skipped = ti.field(i32, ())
        self.items_queued = ti.field(i32, ())
        self.items_written = ti.field(i32, ())   # end of the last queued range that fit
        self._pos = ti.Vector.field(3, f32, ())
        self._fwd = ti.Vector.field(3, f32, ())
        self._right = ti.Vector.field(3, f32, ())
        self._up = ti.Vector.field(3, f32, ())
        self._params = ti.field(f32, 8)  # tan_half, cos_inner, cos_outer, I, bias, spread
        self.set(position, direction, cone_deg, softness_deg, intensity, depth_bias, pcf_spread)
        self._clear()

    @classmethod
    def of(cls, spot):
        """The Spotlight a config.Spot describes."""
        return cls(spot.position, np.subtract(spot.target, spot.position), cone_deg=spot.cone_deg,
                   softness_deg=spot.softness_deg, intensity=spot.intensity,
                   shadow_res=spot.shadow_res)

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
        self._pos[None] = self.position.astype(np.float32)
        self._fwd[None] = f.astype(np.float32)
        self._right[None] = r.astype(np.float32)
        self._up[None] = u.astype(np.float32)
        p = [self.tan_half, math.cos(math.radians(self.cone_deg)), math.cos(math.radians(outer)),
             self.intensity, self.depth_bias, self.pcf_spread, 0.0, 0.0]
        self._params.from_numpy(np.array(p, np.float32))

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

    def render_shadow(self, vertices, triangles, tri_material, n_triangles):
        """Clear and rasterize the opaque triangles (material != 0) into the shadow map."""
        self._clear()
        n = int(max(0, min(int(n_triangles), triangles.shape[0])))
        if n > 0:
            self._ensure_capacity(triangles.shape[0])
            self._setup(vertices, triangles, tri_material, n)
            # ranges are handed out in order, so every slot below items_written was written
            # this frame (a range that did not fit only leaves stale slots above it)
            self._raster(int(self.items_written[None]))

    def add_spheres(self, center, radius, n_spheres):
        n = int(max(0, min(int(n_spheres), center.shape[0])))
        if n > 0:
            self._spheres(center, radius, n)

    def depth_map(self) -> np.ndarray:
        """Stored light view depth per texel (FAR where empty)."""
        return self.depth_bits.to_numpy().view(np.float32).copy()

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _clear(self):
        self.triangles_skipped[None] = 0
        for I in ti.grouped(self.depth_bits):
            self.depth_bits[I] = ti.bit_cast(ti.f32(FAR), i32)

    @ti.func
    def _project(self, p):
        """(texel x, texel y, light view depth z) of world point p."""
        d = p - self._pos[None]
        z = d.dot(self._fwd[None])
        k = 0.5 / (ti.max(z, 1e-12) * self._params[0])
        res = ti.static(float(self.shadow_res))
        return vec3((0.5 + d.dot(self._right[None]) * k) * res,
                    (0.5 + d.dot(self._up[None]) * k) * res, z)

    def _ensure_capacity(self, n):
        if getattr(self, "_tri_screen", None) is None or self._tri_screen.shape[0] < n:
            self._tri_screen = ti.Vector.field(3, f32, (n, 3))  # texel x, y, light depth
            self._tri_box = ti.Vector.field(4, i32, n)          # x0, y0, chunks per row, -
            # every triangle's (row, chunk) items
            self.queue_capacity = 4 * n + QUEUE_MAP_FILLS * self.shadow_res * self.shadow_res // CHUNK
            self._item_triangle = ti.field(i32, self.queue_capacity)
            self._item_index = ti.field(i32, self.queue_capacity)

    @ti.kernel
    def _setup(self, vertices: ti.template(), triangles: ti.template(),
               tri_material: ti.template(), n: i32):
        """Project each triangle into the map (winding made positive) and queue one work
        item per row and CHUNK texels of its bounding box."""
        R = ti.static(self.shadow_res)
        near = ti.static(self.near)
        self.items_queued[None] = 0
        self.items_written[None] = 0
        for t in range(n):
            if tri_material[t] != 0:
                tri = triangles[t]
                a = self._project(vertices[tri[0]])
                b = self._project(vertices[tri[1]])
                c = self._project(vertices[tri[2]])
                if a.z < near or b.z < near or c.z < near:
                    ti.atomic_add(self.triangles_skipped[None], 1)
                else:
                    if _edge(a.x, a.y, b.x, b.y, c.x, c.y) < 0.0:
                        a, b = b, a
                    self._tri_screen[t, 0] = a
                    self._tri_screen[t, 1] = b
                    self._tri_screen[t, 2] = c
                    lo = ti.min(a, b, c)
                    hi = ti.max(a, b, c)
                    x0 = ti.max(ti.cast(ti.ceil(ti.min(ti.max(lo.x - 0.5, -1.0), R + 1.0)), i32), 0)
                    y0 = ti.max(ti.cast(ti.ceil(ti.min(ti.max(lo.y - 0.5, -1.0), R + 1.0)), i32), 0)
                    x1 = ti.min(ti.cast(ti.floor(ti.min(ti.max(hi.x - 0.5, -1.0), R + 1.0)), i32), R - 1)
                    y1 = ti.min(ti.cast(ti.floor(ti.min(ti.max(hi.y - 0.5, -1.0), R + 1.0)), i32), R - 1)
                    if x1 >= x0 and y1 >= y0:
                        chunks = (x1 - x0) // CHUNK + 1
                        items = chunks * (y1 - y0 + 1)
                        self._tri_box[t] = ti.Vector([x0, y0, chunks, 0])
                        base = ti.atomic_add(self.items_queued[None], items)
                        if base + items <= ti.static(self.queue_capacity):
                            for k in range(items):
                                self._item_triangle[base + k] = t
                                self._item_index[base + k] = k
                            ti.atomic_max(self.items_written[None], base + items)
                        else:
                            ti.atomic_add(self.triangles_skipped[None], 1)

    @ti.kernel
    def _raster(self, n_items: i32):
        """One thread per queued item: CHUNK texels of one row of one triangle, unrolled (an
        atomic in a runtime loop loses writes on the Vulkan backend under lavapipe)."""
        for item in range(n_items):
            t = self._item_triangle[item]
            k = self._item_index[item]
            box = self._tri_box[t]
            py = box[1] + k // box[2]
            px0 = box[0] + (k % box[2]) * CHUNK
            a = self._tri_screen[t, 0]
            b = self._tri_screen[t, 1]
            c = self._tri_screen[t, 2]
            area = _edge(a.x, a.y, b.x, b.y, c.x, c.y)
            fy = py + 0.5
            if area > 0.0:
                for o in ti.static(range(CHUNK)):
                    px = px0 + o
                    fx = px + 0.5
                    ea = _edge(b.x, b.y, c.x, c.y, fx, fy)
                    eb = _edge(c.x, c.y, a.x, a.y, fx, fy)
                    ec = _edge(a.x, a.y, b.x, b.y, fx, fy)
                    if px < ti.static(self.shadow_res) and ea >= 0.0 and eb >= 0.0 and ec >= 0.0:
                        z = area / (ea / a.z + eb / b.z + ec / c.z)
                        ti.atomic_min(self.depth_bits[px, py], ti.bit_cast(z, i32))

    @ti.kernel
    def _spheres(self, center: ti.template(), radius: ti.template(), n: i32):
        res = ti.static(float(self.shadow_res))
        for i, j in self.depth_bits:
            sx = ((i + 0.5) / res * 2.0 - 1.0) * self._params[0]
            sy = ((j + 0.5) / res * 2.0 - 1.0) * self._params[0]
            ray = self._fwd[None] + self._right[None] * sx + self._up[None] * sy
            dn = ray.normalized()
            best = ti.bit_cast(self.depth_bits[i, j], f32)
            for k in range(n):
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
                q = self._project(p)
                ref = q.z - self._params[4]
                s = self._params[5]
                lit = 0.0
                for a, b in ti.static(ti.ndrange((-1, 2), (-1, 2))):
                    lit += bilinear_lit(self.depth_bits, self.shadow_res, q.x + a * s, q.y + b * s, ref)
                out = cone * lit / 9.0
        return out
