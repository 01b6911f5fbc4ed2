"""Spotlight light shafts in the dust (ti_render/spotlight.py + VolumeRenderer spotlight=...).

Scene: uniform dust in the box [-1, 1]^3; a spotlight at (0, 3, 0) pointing straight down
(cone 30 deg + 5 deg softness, so the whole box width around y = 0 is inside the full-intensity
cone); an opaque square (two triangles) at y = 1.5 covering x >= 0, so the shadow edge is the
plane x = 0 (it contains the light). A nearly orthographic camera (eye 20 m away along +z,
tan(fov/2) = 0.06) looks at the box: image columns are world x, rows world y, and every view
ray crosses the dust at (almost) constant x and y, i.e. at constant shadow-map coordinates.
"""
import math

import numpy as np
import pytest
import taichi as ti

from ti_render.camera import Camera
from ti_render.shadowmap import ShadowTiles, pcf_lit
from ti_render.spotlight import FAR, Spotlight
from ti_render.volume import VolumeRenderer

from tests.test_volume import fake_raster, make_grid

RES = (96, 64)
TAN_Y = 0.06
EYE_Z = 20.0
LIGHT = (0.0, 3.0, 0.0)
OCC_Y = 1.5


def occluder_fields():
    v = ti.Vector.field(3, ti.f32, 4)
    t = ti.Vector.field(3, ti.i32, 2)
    m = ti.field(ti.i32, 3)
    v.from_numpy(np.array([[0, OCC_Y, -2], [2, OCC_Y, -2], [2, OCC_Y, 2], [0, OCC_Y, 2]],
                          np.float32))
    t.from_numpy(np.array([[0, 1, 2], [0, 2, 3]], np.int32))
    m.from_numpy(np.array([1, 1, 0], np.int32))
    return v, t, m


def setup(shadow_res=128, spread=1.5):
    grid = make_grid(closed=True)
    grid.density.from_numpy(np.full(grid.dims, 0.2, np.float32))
    cam = Camera(eye=(0.0, 0.0, EYE_Z), target=(0.0, 0.0, 0.0),
                 fov_y_deg=2.0 * math.degrees(math.atan(TAN_Y)))
    spot = Spotlight(LIGHT, (0.0, -1.0, 0.0), cone_deg=30.0, softness_deg=5.0, intensity=4.0,
                     shadow_res=shadow_res, pcf_spread=spread)
    v, t, m = occluder_fields()
    spot.render_shadow(v, t, m, 2)
    return grid, cam, spot


def pixel_x(i):
    """World x of column i's ray at the box centre plane z = 0."""
    tan_x = TAN_Y * RES[0] / RES[1]
    return ((i + 0.5) / RES[0] * 2 - 1) * tan_x * EYE_Z


def pixel_y(j):
    return ((j + 0.5) / RES[1] * 2 - 1) * TAN_Y * EYE_Z


def render_pair(grid, cam, spot, method="hull"):
    vol = VolumeRenderer(RES, grid, method=method)
    raster = fake_raster(RES)
    blank = raster.image.to_numpy()
    vol.render(cam, raster, samples=128)
    off_img = raster.image.to_numpy()
    off_L = vol.radiance.to_numpy()
    raster.image.from_numpy(blank)
    vol.render(cam, raster, samples=128, spotlight=spot)
    return vol, raster, blank, off_img, off_L, raster.image.to_numpy(), vol.radiance.to_numpy()


def test_shadow_map_depth(arch):
    _, _, spot = setup()
    d = spot.depth_map()
    r = spot.shadow_res
    # "up" axis of the light frame is world +x here: texels with v > r/2 see the occluder
    assert np.allclose(d[:, r // 2 + 2:], LIGHT[1] - OCC_Y, atol=1e-4)
    assert np.all(d[:, : r // 2 - 2] == np.float32(FAR))
    assert int(spot.triangles_skipped[None]) == 0
    # analytic sphere on the axis, in front of the occluder: nearest hit at 3 - 2.2 - 0.2
    c = ti.Vector.field(3, ti.f32, 1)
    rad = ti.field(ti.f32, 1)
    c.from_numpy(np.array([[0.0, 2.2, 0.0]], np.float32))
    rad.from_numpy(np.array([0.2], np.float32))
    spot.add_spheres(c, rad, 1)
    d = spot.depth_map()
    assert abs(d[r // 2, r // 2] - 0.6) < 0.01, d[r // 2, r // 2]
    assert np.allclose(d[:, -3:], LIGHT[1] - OCC_Y, atol=1e-4)


def test_spheres_in_the_shadow_map_match_ray_casting(arch):
    """Balls off the spot's axis, one reaching past the map's edge, drawn by add_spheres
    (only the texels in each ball's footprint are tested) against a float64 ray cast of
    every texel: the nearest light view depth where a texel's ray enters a ball, FAR where it
    misses them all. A slot of radius 0 (an unused projectile) on a texel's ray draws
    nothing. Texels whose ray grazes a ball within 1e-4 of its radius are not compared."""
    res, position = 96, np.array([0.5, 4.0, -0.3])
    spot = Spotlight(position, (0.1, -1.0, 0.2), cone_deg=35.0, softness_deg=5.0, shadow_res=res)
    tan_half = spot.tan_half
    forward = spot.direction
    helper = np.array([0.0, 1.0, 0.0]) if abs(forward[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(forward, helper)
    right /= np.linalg.norm(right)
    up = np.cross(right, forward)
    # (slope along right, slope along up, light view depth, radius); the third reaches past
    # the map's right edge, the last is an unused slot straight ahead of the light
    placed = [(0.2, 0.3, 3.0, 0.4), (-0.4, -0.1, 3.5, 0.25), (0.97 * tan_half, -0.2, 3.0, 0.5), (0.0, 0.0, 2.0, 0.0)]
    balls = np.array([[*(position + z * (forward + a * right + b * up)), r] for a, b, z, r in placed])
    center = ti.Vector.field(3, ti.f32, len(balls))
    radius = ti.field(ti.f32, len(balls))
    center.from_numpy(balls[:, :3].astype(np.float32))
    radius.from_numpy(balls[:, 3].astype(np.float32))
    spot.render_shadow(*occluder_fields(), 0)   # clears the map
    spot.add_spheres(center, radius, len(balls))
    got = spot.depth_map()

    slope = ((np.arange(res) + 0.5) / res * 2.0 - 1.0) * tan_half
    rays = forward + slope[:, None, None] * right + slope[None, :, None] * up
    rays /= np.linalg.norm(rays, axis=-1, keepdims=True)
    want = np.full((res, res), np.inf)
    grazing = np.zeros((res, res), bool)
    for c, r in zip(balls[:, :3], balls[:, 3]):
        if r <= 0.0:
            continue
        oc = position - c
        b = rays @ oc
        disc = b * b - (oc @ oc - r * r)
        grazing |= np.abs(disc) < 2e-4 * r * r
        hit = disc >= 0.0
        t = -b - np.sqrt(np.where(hit, disc, 0.0))
        want = np.where(hit & (t > 0), np.minimum(want, t * (rays @ forward)), want)
    compare = ~grazing
    assert np.isfinite(want[compare]).sum() > 200, "the balls should cover texels"
    assert (np.isfinite(want) & (np.arange(res)[:, None] == res - 1)).any(), "a ball should reach the map's edge"
    missed = compare & np.isfinite(want)
    assert np.allclose(got[missed], want[missed], rtol=1e-4), "ball depths differ from the ray cast"
    assert np.all(got[compare & ~np.isfinite(want)] == np.float32(FAR)), "texels off every ball must stay empty"


def test_tiled_filter_equals_the_full_filter(arch):
    """ShadowTiles.pcf against pcf_lit at 20,000 receivers over a map of occluders at many
    depths (some texels empty): the same lit fraction within 1e-6 everywhere, map edges and
    spreads of 0.5-3 texels included, with most receivers decided by the tiles alone (the
    receivers are drawn near and far from the occluders, as surfaces and dust are)."""
    res, n = 100, 20_000   # not a multiple of the tile side: partial tiles at the edges
    rng = np.random.default_rng(4)
    depth = np.full((res, res), FAR, np.float32)
    for _ in range(40):   # boxes of constant depth
        x0, y0 = rng.integers(0, res, 2)
        w, h = rng.integers(2, 30, 2)
        depth[x0:x0 + w, y0:y0 + h] = rng.uniform(1.0, 10.0)
    bits = ti.field(ti.i32, (res, res))
    bits.from_numpy(depth.view(np.int32))
    tiles = ShadowTiles(res)
    tiles.update(bits)
    probe = np.stack([rng.uniform(-2, res + 2, n), rng.uniform(-2, res + 2, n), rng.uniform(0.5, 3.0, n),
                      rng.uniform(0.5, 11.0, n)], 1).astype(np.float32)
    queries = ti.Vector.field(4, ti.f32, n)
    queries.from_numpy(probe)
    tiled, full = ti.field(ti.f32, n), ti.field(ti.f32, n)

    @ti.kernel
    def look():
        for k in queries:
            x, y, spread, ref = queries[k]
            tiled[k] = tiles.pcf(bits, x, y, spread, ref)
            full[k] = pcf_lit(bits, res, x, y, spread, ref)

    look()
    a, b = tiled.to_numpy(), full.to_numpy()
    assert np.max(np.abs(a - b)) <= 1e-6, f"tiled and full filters differ by {np.max(np.abs(a - b)):.2e}"
    exact = np.mean((a == 0.0) | (a == 1.0))
    assert 0.3 < exact < 1.0, f"{exact:.0%} of the receivers fully lit or shadowed: the test should hold both kinds"


def test_spot_shafts_lit_shadowed_soft(arch):
    grid, cam, spot = setup()
    vol, _, _, off_img, off_L, on_img, on_L = render_pair(grid, cam, spot)
    spot_L = (on_L - off_L)[..., 0]            # the spot's own in-scattering (same T)
    xs = np.array([pixel_x(i) for i in range(RES[0])])
    ys = np.array([pixel_y(j) for j in range(RES[1])])
    rows = np.abs(ys) < 0.5
    lit_cols = (xs < -0.3) & (xs > -0.9)
    shadow_cols = (xs > 0.3) & (xs < 0.9)
    lit = spot_L[np.ix_(lit_cols, rows)]
    shadow = spot_L[np.ix_(shadow_cols, rows)]
    # (1) the lit cone adds radiance (and the image gets brighter there)
    assert lit.min() > 0.05, lit.min()
    assert np.all(on_img[np.ix_(lit_cols, rows)][..., 0] > off_img[np.ix_(lit_cols, rows)][..., 0])
    # (2) behind the occluder the shaft is absent
    assert shadow.max() < 1e-3 * lit.mean(), (shadow.max(), lit.mean())
    # (not bit-exact: the spot kernel is a different compile of the same arithmetic)
    assert np.allclose(on_img[np.ix_(shadow_cols, rows)], off_img[np.ix_(shadow_cols, rows)],
                       atol=1e-5)
    # (3) soft, alias-free edge: 10-90 % width vs the PCF footprint
    px_world = 2 * TAN_Y * EYE_Z / RES[1]
    for j in np.nonzero(rows)[0][::4]:
        prof = spot_L[:, j]
        near = np.abs(xs) < 0.6
        lo_ref = prof[(xs > 0.3) & (xs < 0.6)].mean()
        hi_ref = prof[(xs < -0.3) & (xs > -0.6)].mean()
        f = (prof - lo_ref) / (hi_ref - lo_ref)
        x = xs[near][::-1]                       # increasing lit fraction: x decreasing
        fn = f[near][::-1]
        assert np.all(np.diff(fn) > -0.02), fn   # monotone (no stair-step aliasing)
        x10 = np.interp(0.1, fn, x)
        x90 = np.interp(0.9, fn, x)
        width = abs(x90 - x10)
        n_mid = np.count_nonzero((fn > 0.05) & (fn < 0.95))
        assert n_mid >= 2, n_mid                 # rises over more than one pixel
        expected = spot.edge_width_world(LIGHT[1] - ys[j])
        assert expected / 2 < width < expected * 2, (j, width, expected, width / px_world)


def test_spot_slices_and_cone(arch):
    grid, cam, spot = setup()
    _, _, _, _, off_L, _, on_L = render_pair(grid, cam, spot, method="slices")
    spot_L = (on_L - off_L)[..., 0]
    xs = np.array([pixel_x(i) for i in range(RES[0])])
    rows = np.abs(np.array([pixel_y(j) for j in range(RES[1])])) < 0.5
    assert spot_L[(xs < -0.3) & (xs > -0.9)][:, rows].min() > 0.05
    assert np.abs(spot_L[(xs > 0.3) & (xs < 0.9)][:, rows]).max() < 1e-3
    # narrow cone that misses the dust entirely: no contribution
    spot.set(cone_deg=2.0, softness_deg=0.5, position=(5.0, 3.0, 0.0))
    vol = VolumeRenderer(RES, grid)
    raster = fake_raster(RES)
    vol.render(cam, raster, samples=64)
    off = raster.image.to_numpy()
    raster = fake_raster(RES)
    vol.render(cam, raster, samples=64, spotlight=spot)
    assert np.allclose(raster.image.to_numpy(), off, atol=1e-6)


@pytest.mark.parametrize("method", ["hull", "slices"])
def test_spot_off_no_regression(cpu, method):
    grid, cam, _ = setup()
    imgs = []
    for kwargs in ({}, {"spotlight": None}):
        vol = VolumeRenderer(RES, grid, method=method)
        raster = fake_raster(RES)
        vol.render(cam, raster, samples=64, **kwargs)
        imgs.append((raster.image.to_numpy(), vol.transmittance.to_numpy()))
    assert np.array_equal(imgs[0][0], imgs[1][0])
    assert np.array_equal(imgs[0][1], imgs[1][1])


def test_spot_lights_surfaces_and_shadows_fall_on_the_ground(arch):
    """The rasterizer lit by the spotlight alone (no sun, no sky): the ground is bright in the
    cone, dark under the occluder (x > 0, the same shadow map the shafts use) and dark beyond
    the cone, with a soft edge at x = 0 no narrower than the PCF footprint."""
    from ti_render.raster import Rasterizer
    res = (320, 240)
    _, _, spot = setup(shadow_res=128)
    v, t, m = occluder_fields()
    m.from_numpy(np.array([1, 1, 0], np.int32))
    raster = Rasterizer(res, max_vertices=4, max_triangles=2, max_spheres=1)
    raster.set_light((0.0, 1.0, 0.0), 0.0, 0.0)
    raster.set_sky((0.0, 0.0, 0.0), (0.0, 0.0, 0.0))
    spheres = ti.Vector.field(3, ti.f32, 1)
    radii = ti.field(ti.f32, 1)
    cam = Camera(eye=(0.0, 0.9, 3.5), target=(0.0, 0.0, 0.0), fov_y_deg=50.0)
    raster.render(cam, v, t, m, 2, spheres, radii, 0, spotlight=spot)
    img = raster.image.to_numpy()[..., 0]
    eye, dirs = ray_dirs_of(cam, res)
    hit = dirs[..., 1] < -1e-3
    tg = np.where(hit, -eye[1] / np.where(hit, dirs[..., 1], -1.0), np.inf)
    ground = eye + dirs * tg[..., None]
    x, z = ground[..., 0], ground[..., 2]
    cone_r = LIGHT[1] * math.tan(math.radians(30.0))
    r = np.hypot(x, z)
    lit = hit & (x < -0.3) & (r < cone_r - 0.3)
    shadowed = hit & (x > 0.3) & (x < 1.5) & (np.abs(z) < 1.5) & (r < cone_r - 0.3)
    outside = hit & (r > LIGHT[1] * math.tan(math.radians(36.0)) + 0.2) & (r < 6.0)
    assert lit.sum() > 200 and shadowed.sum() > 200 and outside.sum() > 200
    assert img[lit].min() > 0.3, img[lit].min()
    assert img[shadowed].max() < 0.05, img[shadowed].max()
    assert img[outside].max() < 0.05, img[outside].max()
    # the edge at x = 0: the lit fraction rises over about the stated width, not in one step
    band = hit & (np.abs(z) < 0.5) & (np.abs(x) < 0.6)
    ramp = band & (img > 0.1 * img[lit].mean()) & (img < 0.9 * img[lit].mean())
    width = np.ptp(x[ramp]) if ramp.any() else 0.0
    expected = spot.edge_width_world(LIGHT[1])
    print(f"ground shadow edge 10-90 % width {width:.3f} m, PCF footprint {expected:.3f} m")
    assert expected / 2 < width < 2 * expected, (width, expected)


def ray_dirs_of(camera, res):
    from tests.test_volume import ray_dirs
    return ray_dirs(camera, res)


def test_shadow_queue_overflow_skips_and_counts(arch):
    """More work than the queue holds: the triangles past it are skipped and counted (no
    stale work from an earlier frame is read), and the next frame is whole again."""
    spot = Spotlight(LIGHT, (0.0, -1.0, 0.0), cone_deg=30.0, softness_deg=5.0, shadow_res=16)
    copies = 60
    v = ti.Vector.field(3, ti.f32, 4 * copies)
    t = ti.Vector.field(3, ti.i32, 2 * copies)
    m = ti.field(ti.i32, 2 * copies)
    quad = np.array([[0, OCC_Y, -2], [2, OCC_Y, -2], [2, OCC_Y, 2], [0, OCC_Y, 2]], np.float32)
    v.from_numpy(np.concatenate([quad - [0, 0.01 * k, 0] for k in range(copies)]).astype(np.float32))
    t.from_numpy(np.concatenate([np.array([[0, 1, 2], [0, 2, 3]]) + 4 * k for k in range(copies)]).astype(np.int32))
    m.from_numpy(np.ones(2 * copies, np.int32))
    spot.render_shadow(v, t, m, 2 * copies)
    assert int(spot.items_queued[None]) > spot.queue_capacity
    assert int(spot.triangles_skipped[None]) > 0
    assert int(spot.items_written[None]) <= spot.queue_capacity
    d = spot.depth_map()
    hit = d[d < FAR]                  # only depths of copies that were drawn, no garbage
    near = LIGHT[1] - OCC_Y
    assert hit.size > 0 and hit.min() >= near - 1e-4 and hit.max() <= near + 0.01 * copies + 1e-4
    spot.render_shadow(v, t, m, 2)
    assert int(spot.triangles_skipped[None]) == 0
    d = spot.depth_map()
    r = spot.shadow_res
    assert np.allclose(d[:, r // 2 + 2:], LIGHT[1] - OCC_Y, atol=1e-4)
    assert np.all(d[:, : r // 2 - 2] == np.float32(FAR))
