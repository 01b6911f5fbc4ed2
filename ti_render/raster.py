"""The camera's frame (Rasterizer): a visibility buffer of the triangles (drawn by
triangles.TriangleRaster), analytic spheres, a ground plane, sky and PCF-filtered sun shadows,
shaded and resolved to the image, in Taichi for ti.cpu and ti.vulkan (int32 and int64 atomics, float32)."""

import numpy as np
import taichi as ti

from ti_sim.fields import HostValues

from .color import SrgbCodec, srgb_to_linear_host
from .config import AMBIENT, SKY_HORIZON, SKY_ZENITH, SUN_DIRECTION, SUN_INTENSITY
from .shadowmap import box_union, pcf_lit
from .triangles import MODE_DEPTH, MODE_SHADOW, ORIGIN_STRIDE, TILE, TriangleRaster, perspective_poly

INF_DEPTH = 1e30
# Positive IEEE floats order like their bit patterns read as int32, so the depth test can be
# an integer atomic_min (no float atomics needed). A camera sample keeps depth and triangle in
# one int64, depth bits high and ID_LOW - id low: one atomic_min finds the nearest triangle
# (at an exact tie the larger id, whatever the threads' order) in a single pass.
INF_DEPTH_BITS = int(np.array([INF_DEPTH], dtype=np.float32).view(np.int32)[0])
ID_LOW = (1 << 31) - 1
NO_TRIANGLE = (INF_DEPTH_BITS << 32) | ID_LOW

KIND_SKY, KIND_TRIANGLE, KIND_SPHERE, KIND_GROUND = 0, 1, 2, 3

# Light-space depth offset (in multiples of the shadow bound radius) so that
# geometry slightly outside the bound still gets a positive depth.
SHADOW_DEPTH_MARGIN = 4.0
# Receiver offsets against shadow acne, in shadow texels. The PCF taps reach
# about (softness + 1) texels sideways; on a surface tilted by theta from the
# light its depth changes by tan(theta) per texel, so the receiver is lifted
# along its normal by that reach times sin(theta) (which keeps it above its own
# plane at every tap) plus a constant.
SHADOW_NORMAL_OFFSET = 0.75
SHADOW_SLOPE_REACH = 1.5
SHADOW_DEPTH_BIAS = 0.5

HAZE_DENSITY = 0.003  # per metre; fades distant surfaces towards the horizon
GROUND_FADE_START = 25.0
GROUND_FADE_END = 120.0

AMBIENT_SKY = (0.60, 0.70, 0.85)  # hemispherical ambient, upper half
AMBIENT_GROUND = (0.35, 0.32, 0.28)  # bounce light from below


def _unit(v):
    v = np.asarray(v, dtype=np.float64)
    n = np.linalg.norm(v)
    if n < 1e-12:
        raise ValueError("direction must be non-zero")
    return v / n


@ti.data_oriented
class Rasterizer:
    """Renders triangles (visibility buffer), spheres, ground and sky.

    Output: `image` (W,H) gamma-encoded RGB in [0,1], index [x, y] with y = 0
    at the bottom (GGUI layout); `depth` (W,H) linear view depth in metres,
    INF_DEPTH for sky. `nearest` holds each internal sample's nearest triangle, depth bits
    and id packed (`visibility()`: the ids as numpy, -1 where no triangle is nearest).
    """

    def __init__(self, res=(640, 360), max_vertices=65536, max_triangles=131072,
                 max_spheres=16, shadow_res=1024, ssaa=1):
        if ssaa not in (1, 2):
            raise ValueError("ssaa must be 1 or 2")
        self.res = (int(res[0]), int(res[1]))
        self.ssaa = int(ssaa)
        self.internal_res = (self.res[0] * self.ssaa, self.res[1] * self.ssaa)
        if max(self.internal_res) >= ORIGIN_STRIDE:
            raise ValueError("resolution too large for packed tile origins")
        self.max_vertices = int(max_vertices)
        self.max_triangles = int(max_triangles)
        self.max_spheres = int(max_spheres)
        self.shadow_res = int(shadow_res)

        iw, ih = self.internal_res
        w, h = self.res
        self.image = ti.Vector.field(3, ti.f32, shape=(w, h))
        self.depth = ti.field(ti.f32, shape=(w, h))
        self._srgb = SrgbCodec()
        self.nearest = ti.field(ti.i64, shape=(iw, ih))
        if self.ssaa > 1:   # the samples, averaged by _resolve; at 1 _shade writes the image itself
            self._radiance = ti.Vector.field(3, ti.f32, shape=(iw, ih))
            self._sample_depth = ti.field(ti.f32, shape=(iw, ih))
        self._shadow_bits = ti.field(ti.i32, shape=(self.shadow_res, self.shadow_res))
        self._sphere_light = ti.Vector.field(4, ti.f32, shape=max(1, self.max_spheres))  # x, y, depth, r
        self._sphere_index = ti.field(ti.i32, shape=max(1, self.max_spheres))  # balls in use
        self._spheres_used = ti.field(ti.i32, shape=())
        self._sphere_box = ti.Vector.field(4, ti.i32, shape=())  # their texels (x0, y0, x1, y1), bounds included

        # The largest triangle needs this many items; the queue must hold at
        # least that so every binning round makes progress.
        tiles_main = (-(-iw // TILE)) * (-(-ih // TILE))
        tiles_shadow = (-(-self.shadow_res // TILE)) ** 2
        self._triangles = TriangleRaster(
            self.max_triangles, max(4 * self.max_triangles, 2 * max(tiles_main, tiles_shadow)))

        vec3 = lambda: ti.Vector.field(3, ti.f32, shape=())  # noqa: E731
        self._cam_eye, self._cam_forward, self._cam_right, self._cam_up = vec3(), vec3(), vec3(), vec3()
        self._cam_tan = ti.Vector.field(2, ti.f32, shape=())
        self._cam_near = ti.field(ti.f32, shape=())

        self._light_dir = vec3()  # unit vector from the scene towards the light
        self._light_intensity = ti.field(ti.f32, shape=())
        self._ambient = ti.field(ti.f32, shape=())
        self._shadow_center = vec3()
        self._shadow_radius = ti.field(ti.f32, shape=())
        self._shadow_right, self._shadow_up, self._shadow_forward = vec3(), vec3(), vec3()
        self._shadow_softness = ti.field(ti.f32, shape=())

        self._color_surface, self._color_crack, self._color_sphere = vec3(), vec3(), vec3()
        self._color_ground_a, self._color_ground_b = vec3(), vec3()
        self._sky_zenith, self._sky_horizon = vec3(), vec3()

        self._settings = HostValues(self, (
            "_color_surface", "_color_crack", "_color_sphere", "_color_ground_a", "_color_ground_b",
            "_sky_zenith", "_sky_horizon", "_light_dir", "_light_intensity", "_ambient", "_shadow_softness",
            "_shadow_center", "_shadow_radius", "_shadow_forward", "_shadow_right", "_shadow_up"))
        self.set_material_colors()
        self.set_sky()
        self._light_direction = _unit(SUN_DIRECTION)
        self._shadow_bound = (np.zeros(3), 10.0)
        self.set_light(SUN_DIRECTION, SUN_INTENSITY, AMBIENT)
        self.set_shadow_bounds((0.0, 0.0, 0.0), 10.0)
        self.set_shadow_softness(1.5)

    # ------------------------------------------------------------------ settings
    def set_material_colors(self, surface=(0.78, 0.76, 0.72), crack=(0.86, 0.52, 0.30),
                            sphere=(0.75, 0.12, 0.10), ground_a=(0.62, 0.63, 0.64),
                            ground_b=(0.52, 0.53, 0.55)):
        """Colours in display (sRGB) space; stored linear for lighting."""
        self._settings.set(_color_surface=srgb_to_linear_host(surface), _color_crack=srgb_to_linear_host(crack),
                           _color_sphere=srgb_to_linear_host(sphere), _color_ground_a=srgb_to_linear_host(ground_a),
                           _color_ground_b=srgb_to_linear_host(ground_b))

    def set_sky(self, zenith=SKY_ZENITH, horizon=SKY_HORIZON):
        """Sky colours (linear RGB) at the zenith and the horizon; distant surfaces fade to
        the horizon colour (a dark room: both near black)."""
        self._settings.set(_sky_zenith=zenith, _sky_horizon=horizon)

    def set_lighting(self, lighting):
        """The sun, ambient and sky of a config.Lighting (its spot is a Spotlight's)."""
        self.set_light(lighting.sun_direction, lighting.sun_intensity, lighting.ambient)
        self.set_sky(lighting.sky_zenith, lighting.sky_horizon)

    def set_light(self, direction, intensity=SUN_INTENSITY, ambient=AMBIENT):
        """`direction` points from the scene towards the light (the sun)."""
        self._light_direction = _unit(direction)
        self._settings.set(_light_dir=self._light_direction, _light_intensity=float(intensity), _ambient=float(ambient))
        self._update_shadow_frame()

    def set_shadow_bounds(self, center, radius):
        """Sphere that the shadow map must cover; tighter = sharper texels."""
        self._shadow_bound = (np.asarray(center, dtype=np.float64), float(radius))
        self._update_shadow_frame()

    def set_shadow_softness(self, texels):
        """Spacing of the 3x3 PCF taps in shadow texels (penumbra width)."""
        self._settings.set(_shadow_softness=float(texels))

    def _update_shadow_frame(self):
        center, radius = self._shadow_bound
        forward = -self._light_direction
        helper = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
        right = _unit(np.cross(forward, helper))
        up = np.cross(right, forward)
        self._settings.set(_shadow_center=center, _shadow_radius=radius, _shadow_forward=forward,
                           _shadow_right=right, _shadow_up=up)

    def triangles_drawn(self):
        """Triangles that survived culling/clipping and were rasterized last frame."""
        return int(self._triangles.drawn[None])

    # --------------------------------------------------------------- projection
    @ti.func
    def _to_view(self, p):
        d = p - self._cam_eye[None]
        return ti.Vector([d.dot(self._cam_right[None]), d.dot(self._cam_up[None]),
                          d.dot(self._cam_forward[None])])

    @ti.func
    def _view_to_screen(self, q):
        # Third component is 1/z: it interpolates linearly in screen space.
        inv_z = 1.0 / q.z
        tan = self._cam_tan[None]
        sx = (0.5 + 0.5 * q.x * inv_z / tan[0]) * self.internal_res[0]
        sy = (0.5 + 0.5 * q.y * inv_z / tan[1]) * self.internal_res[1]
        return ti.Vector([sx, sy, inv_z])

    @ti.func
    def _light_space(self, p):
        d = p - self._shadow_center[None]
        r = self._shadow_radius[None]
        sx = (0.5 + 0.5 * d.dot(self._shadow_right[None]) / r) * self.shadow_res
        sy = (0.5 + 0.5 * d.dot(self._shadow_up[None]) / r) * self.shadow_res
        depth = d.dot(self._shadow_forward[None]) + SHADOW_DEPTH_MARGIN * r
        return ti.Vector([sx, sy, ti.max(depth, 0.0)])

    @ti.func
    def _near(self):
        return self._cam_near[None]

    # ------------------------------------------------------- TriangleRaster's target
    def _pass_res(self, mode):
        return (self.shadow_res, self.shadow_res) if mode == MODE_SHADOW else self.internal_res

    @ti.func
    def _project(self, vertices, triangles, t, mode: ti.template()):
        """Triangle t in the key light's shadow map (MODE_SHADOW, orthographic) or on the
        camera's samples (near-clipped)."""
        tri = triangles[t]
        p0 = vertices[tri[0]]
        p1 = vertices[tri[1]]
        p2 = vertices[tri[2]]
        poly = ti.Matrix.zero(ti.f32, 6, 3)
        n_sub = 0
        if ti.static(mode == MODE_SHADOW):
            s0, s1, s2 = self._light_space(p0), self._light_space(p1), self._light_space(p2)
            for k in ti.static(range(3)):
                poly[0, k], poly[1, k], poly[2, k] = s0[k], s1[k], s2[k]
            n_sub = 1
        else:
            poly, n_sub = perspective_poly(self, p0, p1, p2)
        return poly, n_sub

    @ti.func
    def _store(self, px, py, w, t, mode: ti.template()):
        if ti.static(mode == MODE_SHADOW):
            ti.atomic_min(self._shadow_bits[px, py], ti.bit_cast(w, ti.i32))
        else:
            bits = ti.cast(ti.bit_cast(1.0 / w, ti.i32), ti.i64)
            ti.atomic_min(self.nearest[px, py], (bits << 32) | (ID_LOW - t))

    @ti.func
    def _unpack(self, packed):
        """(triangle id or -1, depth bits) of a `nearest` sample."""
        bits = ti.cast(packed >> 32, ti.i32)
        t = ID_LOW - ti.cast(packed & ID_LOW, ti.i32)
        return ti.select(bits == INF_DEPTH_BITS, -1, t), bits

    def visibility(self):
        """(W, H) int32 numpy: the triangle id nearest at each internal sample, -1 where none
        (`_unpack`'s ids, on the host)."""
        packed = self.nearest.to_numpy()
        ids = ID_LOW - (packed & ID_LOW).astype(np.int32)
        return np.where((packed >> 32) == INF_DEPTH_BITS, -1, ids).astype(np.int32)

    # ------------------------------------------------------------------ kernels
    @ti.kernel
    def _begin_frame(self, eye: ti.math.vec3, forward: ti.math.vec3, right: ti.math.vec3,
                     up: ti.math.vec3, tan_x: ti.f32, tan_y: ti.f32, near: ti.f32):
        self._cam_eye[None] = eye
        self._cam_forward[None] = forward
        self._cam_right[None] = right
        self._cam_up[None] = up
        self._cam_tan[None] = ti.Vector([tan_x, tan_y])
        self._cam_near[None] = near
        self._triangles.drawn[None] = 0
        for x, y in self.nearest:
            self.nearest[x, y] = ti.i64(NO_TRIANGLE)

    @ti.kernel
    def _clear_shadow_with_spheres(self, sphere_center: ti.template(), sphere_radius: ti.template(),
                                   n_spheres: ti.i32):
        # Spheres go into the shadow map analytically; this also clears it. The balls in use
        # (radius > 0) are listed first, in light space, with the texel box that holds them
        # all, so only the texels of that box test them (a ball covers a few hundred of the
        # map's million texels).
        r = self._shadow_radius[None]
        res = ti.static(self.shadow_res)
        ti.loop_config(serialize=True)
        for _ in range(1):
            used = 0
            union = ti.Vector([res, res, -1, -1])  # empty
            for s in range(n_spheres):
                rad = sphere_radius[s]
                if rad > 0.0:
                    d = sphere_center[s] - self._shadow_center[None]
                    c = ti.Vector([d.dot(self._shadow_right[None]), d.dot(self._shadow_up[None]),
                                   d.dot(self._shadow_forward[None]) + SHADOW_DEPTH_MARGIN * r, rad])
                    self._sphere_index[used] = s
                    self._sphere_light[used] = c
                    used += 1
                    box = ti.Vector([0, 0, 0, 0])
                    for a in ti.static(range(2)):  # texel i's centre is at ((i + 0.5) / res * 2 - 1) r
                        first = ti.cast(ti.floor(((c[a] - rad) / r + 1.0) * 0.5 * res - 0.5), ti.i32) - 1
                        last = ti.cast(ti.ceil(((c[a] + rad) / r + 1.0) * 0.5 * res - 0.5), ti.i32) + 1
                        box[a], box[a + 2] = ti.max(first, 0), ti.min(last, res - 1)
                    union = box_union(union, box)
            self._spheres_used[None] = used
            self._sphere_box[None] = union
        for i, j in self._shadow_bits:
            self._shadow_bits[i, j] = ti.bit_cast(ti.f32(INF_DEPTH), ti.i32)
        for i, j in ti.ndrange((self._sphere_box[None][0], self._sphere_box[None][2] + 1),
                               (self._sphere_box[None][1], self._sphere_box[None][3] + 1)):
            x = ((i + 0.5) / res * 2.0 - 1.0) * r
            y = ((j + 0.5) / res * 2.0 - 1.0) * r
            best = INF_DEPTH
            for k in range(self._spheres_used[None]):
                c = self._sphere_light[k]
                d2 = (x - c[0]) ** 2 + (y - c[1]) ** 2
                if d2 < c[3] * c[3]:
                    best = ti.min(best, ti.max(c[2] - ti.sqrt(c[3] * c[3] - d2), 0.0))
            self._shadow_bits[i, j] = ti.bit_cast(ti.f32(best), ti.i32)

    @ti.func
    def _shadow_factor(self, pos, normal, n_dot_l):
        texel = 2.0 * self._shadow_radius[None] / self.shadow_res
        spread = self._shadow_softness[None]
        sin_theta = ti.sqrt(ti.max(1.0 - n_dot_l * n_dot_l, 0.0))
        lift = SHADOW_NORMAL_OFFSET + (spread + SHADOW_SLOPE_REACH) * sin_theta
        q = self._light_space(pos + normal * (lift * texel))
        ref = q.z - SHADOW_DEPTH_BIAS * texel
        return pcf_lit(self._shadow_bits, self.shadow_res, q.x, q.y, spread, ref)

    @ti.func
    def _sky(self, dir_y):
        h = ti.min(ti.max(dir_y, 0.0), 1.0)
        zenith = self._sky_zenith[None]
        horizon = self._sky_horizon[None]
        col = horizon + (zenith - horizon) * ti.sqrt(h)
        if dir_y < 0.0:
            col = horizon * (1.0 - 0.3 * ti.min(-dir_y * 4.0, 1.0))
        return col

    @ti.func
    def _ground_albedo(self, pos, footprint, distance):
        # Box-filtered checker (1 m squares): contrast fades as the pixel
        # footprint grows, so distant ground does not alias.
        w = ti.max(footprint, 1e-4)
        p = ti.Vector([pos.x, pos.z])
        filt = ti.Vector([0.0, 0.0])
        for k in ti.static(range(2)):
            a = ti.abs((p[k] - 0.5 * w) * 0.5 - ti.floor((p[k] - 0.5 * w) * 0.5) - 0.5)
            b = ti.abs((p[k] + 0.5 * w) * 0.5 - ti.floor((p[k] + 0.5 * w) * 0.5) - 0.5)
            filt[k] = 2.0 * (a - b) / w
        checker = 0.5 - 0.5 * filt[0] * filt[1]
        fade = ti.min(ti.max((distance - GROUND_FADE_START) / (GROUND_FADE_END - GROUND_FADE_START),
                             0.0), 1.0)
        checker = checker + (0.5 - checker) * fade
        ga = self._color_ground_a[None]
        gb = self._color_ground_b[None]
        return ga + (gb - ga) * checker

    @ti.kernel
    def _shade(self, vertices: ti.template(), triangles: ti.template(), tri_material: ti.template(),
               sphere_center: ti.template(), spot: ti.template()):
        for px, py in self.nearest:
            eye = self._cam_eye[None]
            forward = self._cam_forward[None]
            tan = self._cam_tan[None]
            near = self._cam_near[None]
            sx = (px + 0.5) / self.internal_res[0] * 2.0 - 1.0
            sy = (py + 0.5) / self.internal_res[1] * 2.0 - 1.0
            # Unit forward component: a point at view depth z is eye + ray * z.
            ray = forward + self._cam_right[None] * (sx * tan[0]) + self._cam_up[None] * (sy * tan[1])
            ray_len = ray.norm()
            ray_dir = ray / ray_len

            kind = KIND_SKY
            best_z = INF_DEPTH
            t_id, depth_bits = self._unpack(self.nearest[px, py])
            if t_id >= 0:
                kind = KIND_TRIANGLE
                best_z = ti.bit_cast(depth_bits, ti.f32)
            sphere_hit = -1
            for k in range(self._spheres_used[None]):
                s = self._sphere_index[k]
                oc = eye - sphere_center[s]
                rad = self._sphere_light[k][3]
                half_b = oc.dot(ray_dir)
                disc = half_b * half_b - (oc.dot(oc) - rad * rad)
                if disc >= 0.0:
                    z = (-half_b - ti.sqrt(disc)) / ray_len
                    if near <= z < best_z:
                        best_z = z
                        kind = KIND_SPHERE
                        sphere_hit = s
            if ray.y < 0.0 and eye.y > 0.0:
                z = -eye.y / ray.y
                if z < best_z:
                    best_z = z
                    kind = KIND_GROUND

            color = self._sky(ray_dir.y)
            if kind != KIND_SKY:
                pos = eye + ray * best_z
                normal = ti.Vector([0.0, 1.0, 0.0])
                albedo = self._color_surface[None]
                if kind == KIND_TRIANGLE:
                    tri = triangles[t_id]
                    v0 = vertices[tri[0]]
                    normal = (vertices[tri[1]] - v0).cross(vertices[tri[2]] - v0).normalized()
                    if tri_material[t_id] == 2:
                        albedo = self._color_crack[None]
                elif kind == KIND_SPHERE:
                    normal = (pos - sphere_center[sphere_hit]).normalized()
                    albedo = self._color_sphere[None]
                else:
                    pos.y = 0.0
                    distance = best_z * ray_len
                    # World size of one sample on the ground, stretched at grazing angles.
                    footprint = distance * 2.0 * tan[1] / self.internal_res[1] / \
                        ti.max(ti.abs(ray_dir.y), 0.05)
                    albedo = self._ground_albedo(pos, footprint, distance)

                light = self._light_dir[None]
                n_dot_l = normal.dot(light)
                direct = 0.0
                if n_dot_l > 0.0:
                    direct = n_dot_l * self._light_intensity[None] * self._shadow_factor(pos, normal, n_dot_l)
                hemi = 0.5 + 0.5 * normal.y
                ambient = (ti.Vector(AMBIENT_SKY) * hemi + ti.Vector(AMBIENT_GROUND) * (1.0 - hemi)) * \
                    self._ambient[None]
                if ti.static(not isinstance(spot, int)):
                    direct += spot.irradiance(pos, normal)
                color = albedo * (direct + ambient)
                haze = 1.0 - ti.exp(-HAZE_DENSITY * best_z * ray_len)
                color = color + (self._sky_horizon[None] - color) * haze
            if ti.static(self.ssaa == 1):
                self.image[px, py] = self._srgb.encode(color)
                self.depth[px, py] = best_z
            else:
                self._radiance[px, py] = color
                self._sample_depth[px, py] = best_z

    @ti.kernel
    def _resolve(self):
        for x, y in self.image:
            acc = ti.Vector([0.0, 0.0, 0.0])
            nearest = INF_DEPTH
            for a, b in ti.static(ti.ndrange(self.ssaa, self.ssaa)):
                acc += self._radiance[x * self.ssaa + a, y * self.ssaa + b]
                nearest = ti.min(nearest, self._sample_depth[x * self.ssaa + a, y * self.ssaa + b])
            self.image[x, y] = self._srgb.encode(acc / (self.ssaa * self.ssaa))
            self.depth[x, y] = nearest

    # ------------------------------------------------------------------ driver
    def render(self, camera, vertices, triangles, tri_material, n_triangles,
               sphere_center, sphere_radius, n_spheres, spotlight=None):
        """Render one frame into `image` and `depth`.

        Pass the same field objects every frame: they are template arguments,
        so new objects trigger a recompile. `spotlight` (a Spotlight whose shadow map
        is already rendered) adds its light, shadowed by that same map.
        """
        n_triangles = int(max(0, min(n_triangles, self.max_triangles, triangles.shape[0])))
        n_spheres = int(max(0, min(n_spheres, sphere_center.shape[0], self.max_spheres)))
        eye, forward, right, up = camera.basis()
        tan_y = camera.tan_half_fov()
        tan_x = tan_y * self.res[0] / self.res[1]
        self._begin_frame(ti.math.vec3(*eye), ti.math.vec3(*forward), ti.math.vec3(*right),
                          ti.math.vec3(*up), tan_x, tan_y, float(camera.near))

        self._clear_shadow_with_spheres(sphere_center, sphere_radius, n_spheres)
        passes = self._triangles
        passes.rasterize(self, vertices, triangles, tri_material, n_triangles, MODE_SHADOW)
        passes.rasterize(self, vertices, triangles, tri_material, n_triangles, MODE_DEPTH)

        self._shade(vertices, triangles, tri_material, sphere_center,
                    0 if spotlight is None else spotlight)
        if self.ssaa > 1:
            self._resolve()

    def to_numpy_rgb8(self):
        """(H, W, 3) uint8, top row first (imageio/PIL layout): `image` rounded to 8 bits in
        one kernel that writes the array in its final layout (a copy of the float image and a
        transpose on the host cost 4 ms a frame at 640x360)."""
        rgb8 = np.empty((self.res[1], self.res[0], 3), np.uint8)
        self._encode_rgb8(rgb8)
        return rgb8

    @ti.kernel
    def _encode_rgb8(self, rgb8: ti.types.ndarray(dtype=ti.u8, ndim=3)):
        top = ti.static(self.res[1] - 1)
        for x, y in self.image:
            c = self.image[x, y]
            for k in ti.static(range(3)):
                rgb8[top - y, x, k] = ti.cast(ti.min(ti.max(c[k] * 255.0 + 0.5, 0.0), 255.0), ti.u8)
