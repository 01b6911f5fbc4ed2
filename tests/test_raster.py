"""Rasterizer correctness tests on ti.cpu and (when available) ti.vulkan:
depth, coverage/fill rule, culling, spheres, shadows and determinism."""

import math

import numpy as np
import pytest
import taichi as ti

from app.backend import init_taichi
from ti_render.camera import Camera
from ti_render.raster import INF_DEPTH, Rasterizer

RES = (160, 120)
MAX_V = 512
MAX_T = 512
MAX_S = 4

# Corner index = 4*x + 2*y + z; each face as a quad wound CCW seen from outside.
BOX_QUADS = [((0, 1, 3, 2), 0, 0), ((4, 6, 7, 5), 0, 1), ((0, 4, 5, 1), 1, 0),
             ((2, 3, 7, 6), 1, 1), ((0, 2, 6, 4), 2, 0), ((1, 5, 7, 3), 2, 1)]


def box_mesh(lo, hi, interior_planes=None):
    """12 outward CCW triangles; faces lying on `interior_planes[axis]` get material 0."""
    lo = np.asarray(lo, dtype=np.float64)
    hi = np.asarray(hi, dtype=np.float64)
    corners = np.array([[x, y, z] for x in (0, 1) for y in (0, 1) for z in (0, 1)], dtype=np.float64)
    verts = lo + corners * (hi - lo)
    tris, mats = [], []
    for (a, b, c, d), axis, side in BOX_QUADS:
        plane = (hi if side else lo)[axis]
        hidden = interior_planes is not None and any(
            abs(plane - p) < 1e-9 for p in interior_planes.get(axis, ()))
        for tri in ((a, b, c), (a, c, d)):
            tris.append(tri)
            mats.append(0 if hidden else 1)
    return verts, np.array(tris, dtype=np.int64), np.array(mats, dtype=np.int64)


def merge(meshes):
    verts, tris, mats = [], [], []
    offset = 0
    for v, t, m in meshes:
        verts.append(v)
        tris.append(t + offset)
        mats.append(m)
        offset += len(v)
    return np.concatenate(verts), np.concatenate(tris), np.concatenate(mats)


class Scene:
    """Caller-owned input fields, reused for every render so kernels compile once."""

    def __init__(self):
        self.vertices = ti.Vector.field(3, ti.f32, MAX_V)
        self.triangles = ti.Vector.field(3, ti.i32, MAX_T)
        self.material = ti.field(ti.i32, MAX_T)
        self.sphere_center = ti.Vector.field(3, ti.f32, MAX_S)
        self.sphere_radius = ti.field(ti.f32, MAX_S)
        self.n_triangles = 0
        self.n_spheres = 0

    def load(self, verts=None, tris=None, mats=None, spheres=()):
        v = np.zeros((MAX_V, 3), np.float32)
        t = np.zeros((MAX_T, 3), np.int32)
        m = np.zeros(MAX_T, np.int32)
        if verts is not None:
            v[:len(verts)] = verts
            t[:len(tris)] = tris
            m[:len(mats)] = mats
            self.n_triangles = len(tris)
        else:
            self.n_triangles = 0
        c = np.zeros((MAX_S, 3), np.float32)
        r = np.zeros(MAX_S, np.float32)
        for i, (center, radius) in enumerate(spheres):
            c[i] = center
            r[i] = radius
        self.n_spheres = len(spheres)
        self.vertices.from_numpy(v)
        self.triangles.from_numpy(t)
        self.material.from_numpy(m)
        self.sphere_center.from_numpy(c)
        self.sphere_radius.from_numpy(r)

    def render(self, rast, camera):
        rast.render(camera, self.vertices, self.triangles, self.material, self.n_triangles,
                    self.sphere_center, self.sphere_radius, self.n_spheres)


@pytest.fixture(scope="module", params=["cpu", "vulkan"])
def env(request):
    try:
        init_taichi(request.param, log_level=ti.WARN)
    except Exception as exc:  # no Vulkan driver: the CPU run still covers the logic
        pytest.skip(f"{request.param} unavailable: {exc}")
    rast = Rasterizer(res=RES, max_vertices=MAX_V, max_triangles=MAX_T, max_spheres=MAX_S,
                      shadow_res=512)
    scene = Scene()
    scene.arch_name = request.param
    yield rast, scene
    ti.reset()


def project(camera, points, res):
    """Pixel coordinates (x right, y up) of world points, same model as the rasterizer."""
    eye, forward, right, up = (a.astype(np.float64) for a in camera.basis())
    tan_y = camera.tan_half_fov()
    tan_x = tan_y * res[0] / res[1]
    d = np.asarray(points, dtype=np.float64) - eye
    z = d @ forward
    sx = (0.5 + 0.5 * (d @ right) / z / tan_x) * res[0]
    sy = (0.5 + 0.5 * (d @ up) / z / tan_y) * res[1]
    return np.stack([sx, sy], axis=1)


def convex_hull_area(points):
    pts = sorted(map(tuple, points))

    def half(seq):
        out = []
        for p in seq:
            while len(out) >= 2 and ((out[-1][0] - out[-2][0]) * (p[1] - out[-2][1]) -
                                     (out[-1][1] - out[-2][1]) * (p[0] - out[-2][0])) <= 0:
                out.pop()
            out.append(p)
        return out

    hull = half(pts)[:-1] + half(pts[::-1])[:-1]
    x = np.array([p[0] for p in hull])
    y = np.array([p[1] for p in hull])
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


CUBE_LO, CUBE_HI = (-0.5, 0.5, -0.5), (0.5, 1.5, 0.5)


def test_cube_depth_and_silhouette(env):
    rast, scene = env
    scene.load(*box_mesh(CUBE_LO, CUBE_HI))
    camera = Camera(eye=(0.0, 1.0, 3.0), target=(0.0, 1.0, 0.0), fov_y_deg=60.0)
    scene.render(rast, camera)
    depth = rast.depth.to_numpy()
    cx, cy = RES[0] // 2, RES[1] // 2
    assert abs(depth[cx, cy] - 2.5) < 1e-3, f"front face depth {depth[cx, cy]} != 2.5"
    assert rast.visibility()[cx, cy] >= 0, "cube centre pixel shows no triangle"
    corner = rast.visibility()[2, RES[1] - 3]
    assert corner == -1, f"pixel far outside the cube shows triangle {corner}"

    # Oblique view: the silhouette is a hexagon; compare with the projected hull.
    camera = Camera(eye=(2.2, 2.4, 2.9), target=(0.0, 1.0, 0.0), fov_y_deg=55.0)
    scene.render(rast, camera)
    covered = int((rast.visibility() >= 0).sum())
    corners = np.array([[x, y, z] for x in (-0.5, 0.5) for y in (0.5, 1.5) for z in (-0.5, 0.5)])
    expected = convex_hull_area(project(camera, corners, RES))
    assert abs(covered - expected) / expected < 0.03, \
        f"silhouette {covered} px vs analytic {expected:.1f} px"
    assert rast.triangles_drawn() == 6, f"expected 3 faces drawn, got {rast.triangles_drawn()} tris"


def test_split_cube_matches_single_cube(env):
    rast, scene = env
    camera = Camera(eye=(2.0, 2.6, 2.4), target=(0.0, 1.0, 0.0), fov_y_deg=55.0)
    rast.set_shadow_bounds((0.0, 1.0, 0.0), 3.0)
    scene.load(*box_mesh(CUBE_LO, CUBE_HI))
    scene.render(rast, camera)
    single = rast.to_numpy_rgb8().astype(np.int32)
    single_cov = int((rast.visibility() >= 0).sum())

    interior = {0: (0.0,), 1: (1.0,), 2: (0.0,)}
    parts = []
    for x0 in (-0.5, 0.0):
        for y0 in (0.5, 1.0):
            for z0 in (-0.5, 0.0):
                parts.append(box_mesh((x0, y0, z0), (x0 + 0.5, y0 + 0.5, z0 + 0.5), interior))
    scene.load(*merge(parts))
    scene.render(rast, camera)
    split = rast.to_numpy_rgb8().astype(np.int32)
    split_cov = int((rast.visibility() >= 0).sum())
    rast.set_shadow_bounds((0.0, 0.0, 0.0), 10.0)

    diff = np.abs(single - split).max(axis=2)
    bad = int((diff > 2).sum())
    # Only the outer silhouette may differ (its edges now have mid-points).
    assert bad <= 6, f"{bad} pixels differ by more than 2/255 (max {diff.max()})"
    assert abs(single_cov - split_cov) <= 6, f"coverage {single_cov} vs {split_cov}"


def test_sphere_depth(env):
    rast, scene = env
    center, radius = np.array([0.3, 1.2, -0.4]), 0.5
    scene.load(spheres=[(center, radius)])
    camera = Camera(eye=(0.3, 1.2, 3.6), target=center, fov_y_deg=50.0)
    scene.render(rast, camera)
    px, py = RES[0] // 2, RES[1] // 2
    origin, direction = camera.ray_through((px + 0.5) / RES[0], (py + 0.5) / RES[1], RES[0] / RES[1])
    oc = origin - center
    b = float(oc @ direction)
    t = -b - math.sqrt(b * b - (float(oc @ oc) - radius ** 2))
    _, forward, _, _ = camera.basis()
    expected = t * float(direction @ forward)
    got = rast.depth.to_numpy()[px, py]
    assert abs(got - expected) < 1e-3, f"sphere depth {got} vs {expected}"
    assert abs(expected - (4.0 - radius)) < 1e-2, "test setup: centre ray should hit the near pole"
    assert rast.depth.to_numpy()[2, RES[1] - 3] >= INF_DEPTH * 0.5, "sky pixel must have infinite depth"


def test_back_face_culling(env):
    rast, scene = env
    camera = Camera(eye=(0.0, 1.0, 3.0), target=(0.0, 1.0, 0.0), fov_y_deg=60.0)
    verts = np.array([[-0.5, 0.5, 0.0], [0.5, 0.5, 0.0], [0.0, 1.5, 0.0]])
    scene.load(verts, np.array([[0, 2, 1]]), np.array([1]))  # clockwise seen from +z
    scene.render(rast, camera)
    assert (rast.visibility() >= 0).sum() == 0, "clockwise triangle was drawn"
    assert rast.triangles_drawn() == 0, "culled triangle counted as drawn"
    scene.load(verts, np.array([[0, 1, 2]]), np.array([1]))
    scene.render(rast, camera)
    assert (rast.visibility() >= 0).sum() > 100, "counter-clockwise triangle missing"
    assert rast.triangles_drawn() == 1


def test_near_plane_clipping(env):
    rast, scene = env
    # A floor quad passing under and behind the camera: must be clipped, not dropped.
    verts = np.array([[-50, 0.2, -50], [-50, 0.2, 50], [50, 0.2, 50], [50, 0.2, -50]], dtype=np.float64)
    scene.load(verts, np.array([[0, 1, 2], [0, 2, 3]]), np.array([1, 1]))
    camera = Camera(eye=(0.0, 1.0, 0.0), target=(0.0, 0.6, -3.0), fov_y_deg=60.0)
    scene.render(rast, camera)
    vis = rast.visibility()
    assert (vis[:, 0] >= 0).all(), "bottom row should show the clipped floor quad"
    assert (vis[:, -1] < 0).all(), "top row should be sky"


def ground_brightness(rast, camera, world_points):
    img = rast.image.to_numpy().mean(axis=2)
    pix = project(camera, world_points, RES).astype(int)
    return np.array([img[x, y] for x, y in pix])


def test_shadow_darkens_ground_softly(env):
    rast, scene = env
    rast.set_material_colors(ground_a=(0.6, 0.6, 0.6), ground_b=(0.6, 0.6, 0.6))
    rast.set_light((0.0, 1.0, 0.0), 1.8, 0.55)  # straight down: the shadow sits under the box
    rast.set_shadow_bounds((0.0, 1.0, 0.0), 3.0)
    scene.load(*box_mesh((-0.5, 1.0, -0.5), (0.5, 1.5, 0.5)))
    camera = Camera(eye=(0.0, 4.0, 3.5), target=(0.0, 0.0, 0.0), fov_y_deg=60.0)
    scene.render(rast, camera)
    under, far = ground_brightness(rast, camera, [[0.0, 0.0, 0.0], [2.0, 0.0, 0.0]])
    assert under < far - 0.1, f"ground under the box ({under:.3f}) not darker than far ground ({far:.3f})"

    # Close-up of the shadow edge at x = 0.5, seen from the lit side so the box
    # does not hide it; walk across it on the ground.
    camera = Camera(eye=(2.0, 1.6, 0.3), target=(0.5, 0.0, 0.0), fov_y_deg=50.0)
    scene.render(rast, camera)
    under, far = ground_brightness(rast, camera, [[0.2, 0.0, 0.0], [0.8, 0.0, 0.0]])
    points = np.stack([np.linspace(0.3, 0.7, 201), np.zeros(201), np.zeros(201)], 1)
    line = ground_brightness(rast, camera, points)
    pix = project(camera, points, RES).astype(int)
    step = far - under
    mid = (line > under + 0.1 * step) & (line < far - 0.1 * step)
    penumbra_pixels = len({tuple(p) for p in pix[mid]})
    assert penumbra_pixels >= 2, \
        f"shadow edge is hard: {penumbra_pixels} intermediate pixel(s); profile {np.round(line, 3)}"

    rast.set_material_colors()
    rast.set_light((0.45, 0.85, 0.3), 1.8, 0.55)
    rast.set_shadow_bounds((0.0, 0.0, 0.0), 10.0)


def test_balls_cast_discs_of_their_radius_below_them(env):
    """Two balls far apart under a light straight down: each one's shadow is a disc of its own
    radius on the ground right below it (dark at its centre and at 0.6 radii, lit at 1.6),
    whichever part of the shadow map it falls on; elsewhere the ground is lit."""
    rast, scene = env
    rast.set_material_colors(ground_a=(0.6, 0.6, 0.6), ground_b=(0.6, 0.6, 0.6))
    rast.set_light((0.0, 1.0, 0.0), 1.8, 0.55)
    rast.set_shadow_bounds((0.0, 0.5, 0.0), 3.0)
    balls = [((-1.2, 1.0, -0.6), 0.3), ((1.5, 0.8, 0.9), 0.2)]
    scene.load(spheres=balls)
    camera = Camera(eye=(0.0, 0.6, 5.0), target=(0.0, 0.0, 0.0), fov_y_deg=70.0)
    scene.render(rast, camera)
    far = ground_brightness(rast, camera, [[0.0, 0.0, 0.0]])[0]
    for (x, _, z), r in balls:
        centre, inside, outside = ground_brightness(rast, camera, [[x, 0.0, z], [x + 0.6 * r, 0.0, z],
                                                                   [x + 1.6 * r, 0.0, z]])
        assert centre < far - 0.1 and inside < far - 0.1, \
            f"no shadow below the ball at x = {x}: {centre:.3f}, {inside:.3f} against lit ground {far:.3f}"
        assert outside == pytest.approx(far, abs=0.02), \
            f"the ground 1.6 radii from the ball at x = {x} is shaded: {outside:.3f} against {far:.3f}"

    rast.set_material_colors()
    rast.set_light((0.45, 0.85, 0.3), 1.8, 0.55)
    rast.set_shadow_bounds((0.0, 0.0, 0.0), 10.0)


def test_deterministic_and_in_range(env):
    rast, scene = env
    cube = box_mesh(CUBE_LO, CUBE_HI)
    verts, tris, mats = cube
    mats = mats.copy()
    mats[2:4] = 2  # one crack face
    scene.load(verts, tris, mats, spheres=[((1.2, 0.4, 0.5), 0.4)])
    camera = Camera(eye=(3.0, 2.5, 4.0), target=(0.0, 0.7, 0.0))
    scene.render(rast, camera)
    first = rast.image.to_numpy()
    first_depth = rast.depth.to_numpy()
    scene.render(rast, camera)
    second = rast.image.to_numpy()
    assert np.array_equal(first, second), "two renders of the same frame differ"
    assert np.array_equal(first_depth, rast.depth.to_numpy()), "depth differs between renders"
    assert first.min() >= 0.0 and first.max() <= 1.0, f"image outside [0,1]: {first.min()}..{first.max()}"
    rgb8 = rast.to_numpy_rgb8()
    assert rgb8.shape == (RES[1], RES[0], 3) and rgb8.dtype == np.uint8
    # Top row of the uint8 image is the top of the screen (sky), GGUI row y = H-1.
    assert np.array_equal(rgb8[0], np.clip(first[:, -1] * 255 + 0.5, 0, 255).astype(np.uint8))


def test_screen_filling_box_covers_the_view(env):
    """Every pixel of a box around the camera is covered (its cost is a benchmark's to measure)."""
    rast, scene = env
    scene.load(*box_mesh((-20.0, -20.0, -21.0), (20.0, 20.0, -1.0)))
    camera = Camera(eye=(0.0, 0.0, 0.0), target=(0.0, 0.0, -1.0), fov_y_deg=60.0)
    scene.render(rast, camera)
    assert (rast.visibility() >= 0).all(), "box should cover the whole view"


def test_camera_helpers():
    camera = Camera(eye=(0.0, 1.0, 5.0), target=(0.0, 1.0, 0.0))
    camera.orbit(0.3, 10.0)  # pitch must clamp below the pole
    _, forward, right, up = camera.basis()
    assert forward[1] > -1.0 + 1e-4 and np.all(np.isfinite(right)), "pitch not clamped"
    assert abs(camera.distance - 5.0) < 1e-6, "orbit changed the distance"
    camera.zoom(0.5)
    assert abs(camera.distance - 2.5) < 1e-6
    camera.zoom(1e-6)
    assert camera.distance >= camera.min_distance - 1e-9, "zoom not clamped"
    origin, direction = camera.ray_through(0.5, 0.5, 16 / 9)
    assert np.allclose(direction, forward, atol=1e-6), "centre ray must look along forward"
    _, d_top = camera.ray_through(0.5, 1.0, 1.0)
    assert d_top @ up > 0, "v = 1 must be the top of the screen"
    target = camera.target.copy()
    camera.pan(0.1, 0.0)
    assert np.linalg.norm(camera.target - target) > 0


def test_srgb_tables_match_the_transfer_function(arch):
    """SrgbCodec against the sRGB formulas (IEC 61966-2-1) in float64 at 200,001 values of
    [0, 1], both knees included: encode and decode within 1e-6, and a round trip within 2e-6
    (the 8-bit picture changes only where a value lies within that of a rounding step)."""
    from ti_render.color import SrgbCodec, linear_to_srgb_host, srgb_to_linear_host
    n = 200_001
    x = np.linspace(0.0, 1.0, n)
    values = ti.Vector.field(3, ti.f32, n)
    encoded, decoded, round_trip = (ti.Vector.field(3, ti.f32, n) for _ in range(3))
    values.from_numpy(np.repeat(x[:, None], 3, 1).astype(np.float32))
    codec = SrgbCodec()

    @ti.kernel
    def run():
        for k in values:
            encoded[k] = codec.encode(values[k])
            decoded[k] = codec.decode(values[k])
            round_trip[k] = codec.decode(codec.encode(values[k]))

    run()
    x32 = x.astype(np.float32).astype(np.float64)
    assert np.max(np.abs(encoded.to_numpy()[:, 0] - linear_to_srgb_host(x32))) <= 1e-6
    assert np.max(np.abs(decoded.to_numpy()[:, 0] - srgb_to_linear_host(x32).astype(np.float64))) <= 1e-6
    assert np.max(np.abs(round_trip.to_numpy()[:, 0] - x32)) <= 2e-6
