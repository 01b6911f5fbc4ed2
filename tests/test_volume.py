"""Dust volume renderer (ti_render/volume.py): analytic transmittance, convergence, alias-free
dust/geometry intersection against the slice baseline, and the empty-grid fast path."""
import math
import types

import numpy as np
import pytest
import taichi as ti

from ti_render.camera import Camera
from ti_render.volume import INF_DEPTH, VolumeConfig, VolumeRenderer
from ti_sim.config import DustConfig
from ti_sim.dust import DustGrid

SIGMA = VolumeConfig().extinction


def fake_raster(res, background=0.5, depth=None):
    r = types.SimpleNamespace()
    r.res = res
    r.image = ti.Vector.field(3, ti.f32, shape=res)
    r.depth = ti.field(ti.f32, shape=res)
    r.image.from_numpy(np.full(res + (3,), background, np.float32))
    r.depth.from_numpy(np.full(res, INF_DEPTH, np.float32) if depth is None
                       else depth.astype(np.float32))
    return r


def make_grid(closed=False, resolution=32):
    return DustGrid(DustConfig(enabled=True, resolution=resolution), (-1, -1, -1), (1, 1, 1),
                    closed=closed)


def ray_dirs(camera, res):
    """Unit ray directions per pixel (float64), the rasterizer's pixel-centre convention."""
    eye, f, r, u = (a.astype(np.float64) for a in camera.basis())
    ty = camera.tan_half_fov()
    tx = ty * res[0] / res[1]
    sx = (np.arange(res[0]) + 0.5) / res[0] * 2 - 1
    sy = (np.arange(res[1]) + 0.5) / res[1] * 2 - 1
    ray = f + r * (sx[:, None, None] * tx) + u * (sy[None, :, None] * ty)
    return eye, ray / np.linalg.norm(ray, axis=-1, keepdims=True)


def test_uniform_box_transmittance(arch):
    grid = make_grid()
    rho = 1.0
    dens = np.zeros(grid.dims, np.float32)
    dens[8:24, 8:24, 12:20] = rho       # slab 1 x 1 x 0.5 m
    grid.density.from_numpy(dens)
    res = (33, 33)
    cam = Camera(eye=(0.0, 0.0, 4.0), target=(0.0, 0.0, 0.0), fov_y_deg=20.0)
    raster = fake_raster(res)
    vol = VolumeRenderer(res, grid)
    vol.render(cam, raster, samples=512)
    T = vol.transmittance.to_numpy()
    eye, d = ray_dirs(cam, res)
    h = grid.h
    # trilinear reconstruction: density ramps between the outermost filled cell centres and
    # the empty neighbours' centres, so the z integral of the profile is exactly 8 h / |d_z|
    # wherever the ray stays on the x/y plateau (between the filled cells' centres).
    L = 8 * h / np.abs(d[..., 2])
    z_lo, z_hi = -1 + 11.5 * h, -1 + 20.5 * h
    plateau = (-1 + 8.5 * h, -1 + 23.5 * h)
    mask = np.ones(res, bool)
    for z in (z_lo, z_hi):
        t = (z - eye[2]) / d[..., 2]
        for a in (0, 1):
            x = eye[a] + t * d[..., a]
            mask &= (x > plateau[0]) & (x < plateau[1])
    assert mask.sum() > 100
    expected = np.exp(-SIGMA * rho * L)
    err = np.abs(T - expected)[mask]
    assert err.max() < 1e-3, err.max()
    # pixels whose rays miss the slab entirely see no dust
    assert T[0, 0] == pytest.approx(1.0, abs=1e-6) or not mask[0, 0]
    c = vol.counters()
    assert c["bricks_nonempty"] == 2 * 2 * 2 and c["samples_taken"] > 0


def gaussian_setup(cpu_res=(33, 33)):
    grid = make_grid()
    h = grid.h
    centre = -1 + 16.5 * h
    s = 4 * h
    rho0 = 0.8
    x = -1 + (np.arange(grid.dims[0]) + 0.5) * h
    r2 = (x[:, None, None] - centre) ** 2 + (x[None, :, None] - centre) ** 2 \
        + (x[None, None, :] - centre) ** 2
    grid.density.from_numpy((rho0 * np.exp(-r2 / (2 * s * s))).astype(np.float32))
    cam = Camera(eye=(centre, centre, 4.0), target=(centre, centre, centre), fov_y_deg=30.0)
    return grid, cam, centre, s, rho0


def test_gaussian_blob_closed_form_and_convergence(arch):
    grid, cam, centre, s, rho0 = gaussian_setup()
    res = (33, 33)
    # line integral along the central ray (z from -1 to 1 inside the grid)
    k = s * math.sqrt(2.0)
    integral = rho0 * s * math.sqrt(math.pi / 2) * (math.erf((1 - centre) / k)
                                                   - math.erf((-1 - centre) / k))
    expected = math.exp(-SIGMA * integral)
    vol = VolumeRenderer(res, grid)
    raster = fake_raster(res)   # one raster: its fields are template args (no recompiles)
    blank = raster.image.to_numpy()

    def render(samples):
        raster.image.from_numpy(blank)
        vol.render(cam, raster, samples=samples)
        return vol.transmittance.to_numpy(), raster.image.to_numpy()

    T, _ = render(1024)
    assert abs(T[16, 16] - expected) < 2e-3, (T[16, 16], expected)
    errors = []
    for n in (2, 4, 8):   # samples per grid diagonal (3.5 m); blob sigma 0.25 m
        t_n, _ = render(n)
        t_ref, _ = render(16 * n)
        errors.append(float(np.sqrt(np.mean((t_n - t_ref) ** 2))))
    assert errors[0] > errors[1] > errors[2], errors
    assert errors[2] < 0.1 * errors[0], errors


def test_plane_intersection_no_stepping_vs_slices(arch):
    grid = make_grid(closed=True)
    grid.density.from_numpy(np.full(grid.dims, 0.5, np.float32))
    res = (128, 16)
    # narrow view (tan_x = 0.17): every ray stays inside the dust box's side faces
    cam = Camera(eye=(0.0, 0.0, 4.0), target=(0.0, 0.0, 0.0), fov_y_deg=2.5)
    # tilted opaque plane: view depth from 3.0 m to 5.0 m across the row (through the dust)
    depth = np.repeat((3.0 + 2.0 * (np.arange(res[0]) + 0.5) / res[0])[:, None], res[1], 1)
    steps = {}
    for method in ("hull", "slices"):
        raster = fake_raster(res, background=0.5, depth=depth)
        vol = VolumeRenderer(res, grid, method=method)
        vol.render(cam, raster, samples=16)       # equal cost: 16 samples / 16 slices
        row_T = vol.transmittance.to_numpy()[:, res[1] // 2]
        row_img = raster.image.to_numpy()[:, res[1] // 2, 0]
        steps[method] = (np.abs(np.diff(row_T)).max(), np.abs(np.diff(row_img)).max())
    bound = 0.03
    assert steps["hull"][0] < bound and steps["hull"][1] < bound, steps
    assert steps["slices"][0] > bound and steps["slices"][1] > bound, steps


@pytest.mark.parametrize("method", ["hull", "slices"])
def test_empty_grid_leaves_image(arch, method):
    grid = make_grid()
    res = (32, 24)
    raster = fake_raster(res)
    rng = np.random.default_rng(0)
    before = rng.random(res + (3,)).astype(np.float32)
    raster.image.from_numpy(before)
    vol = VolumeRenderer(res, grid, method=method)
    vol.render(Camera(), raster)
    assert np.array_equal(raster.image.to_numpy(), before)
    assert vol.counters() == {"bricks_nonempty": 0, "pixels_marched": 0, "samples_taken": 0}
    assert np.all(vol.transmittance.to_numpy() == 1.0)


def gaussian_light_optical_depth(points, light, centre, sigma, peak):
    """Closed form of the integral of a Gaussian blob's density from each point to infinity
    along the unit direction `light`."""
    from scipy.special import erf
    rel = points - centre
    b = rel @ light
    d2 = (rel * rel).sum(-1) - b * b
    return peak * np.exp(-d2 / (2 * sigma ** 2)) * sigma * np.sqrt(np.pi / 2) \
        * (1 - erf(b / (np.sqrt(2) * sigma)))


@pytest.mark.parametrize("light", [(0.45, 0.85, 0.3), (-0.9, 0.2, 0.4)])
def test_light_sweep_matches_closed_form(arch, light):
    """The per-cell transmittance towards the key light (the slice sweep) against the
    closed-form optical depth of a Gaussian blob, for a light whose dominant axis is y and
    one whose dominant axis is -x; the error falls as the stride grows."""
    grid = make_grid(resolution=32)
    h = grid.h
    axes = [grid.lower[a] + (np.arange(grid.dims[a]) + 0.5) * h for a in range(3)]
    P = np.stack(np.meshgrid(*axes, indexing="ij"), -1)
    centre, sigma, peak = np.array([0.1, 0.0, -0.1]), 0.3, 1.5
    rho = peak * np.exp(-((P - centre) ** 2).sum(-1) / (2 * sigma ** 2))
    grid.density.from_numpy(rho.astype(np.float32))
    l = np.asarray(light, np.float64) / np.linalg.norm(light)
    expected = np.exp(-SIGMA * gaussian_light_optical_depth(P, l, centre, sigma, peak))
    assert expected.min() < 0.3          # the blob does shadow itself
    errors = {}
    default = VolumeConfig().light_stride
    for stride in (1, default, 16):
        vol = VolumeRenderer((8, 8), grid, config=VolumeConfig(light_stride=stride))
        vol.key_light.sweep(l.astype(np.float32))   # the light pass alone (render() runs it first)
        err = np.abs(vol.light_transmittance.to_numpy() - expected)
        errors[stride] = (float(err.max()), float(err.mean()))
    print(f"light {light}: (max, mean) error by stride {errors}")
    assert errors[default][0] < 0.02 and errors[default][1] < 0.002, errors
    assert errors[1][1] > errors[default][1] > errors[16][1], errors
    if arch == "cpu":   # the CPU sweeps in one serial kernel; a GPU launches a kernel a slice
        swept = vol.light_transmittance.to_numpy()
        vol.light_transmittance.fill(0.0)
        vol.key_light.sweep(l.astype(np.float32), per_slice=True)
        assert np.array_equal(vol.light_transmittance.to_numpy(), swept), "serial sweep != slice kernels"


def test_downsampled_march_matches_full_and_keeps_silhouettes(cpu):
    """VolumeConfig.downsample = 2: one ray per 2x2 pixels, upsampled by depth. On a smooth
    blob the pixels match the full-resolution march to within the bilinear interpolation
    error (max 0.011 here); an opaque board in front of the dust over the left half keeps
    every one of its pixels dust-free (T = 1 exactly, no bleeding across the silhouette),
    the pixels beside it march their own rays, and about a quarter of the rays are marched."""
    grid, cam, centre, s, rho0 = gaussian_setup()
    res = (64, 48)
    depth = np.full(res, INF_DEPTH, np.float32)
    depth[:29] = 2.0                       # the board, 2 m in front of the eye: before the grid
    out = {}
    for factor in (1, 2):
        raster = fake_raster(res, depth=depth)
        vol = VolumeRenderer(res, grid, config=VolumeConfig(downsample=factor))
        vol.render(cam, raster, samples=256)
        out[factor] = vol.transmittance.to_numpy(), vol.counters()["pixels_marched"]
    (full, marched_full), (half, marched_half) = out[1], out[2]
    assert np.all(half[:29] == 1.0) and np.all(full[:29] == 1.0)
    open_side = full[29:] < 0.999
    assert open_side.sum() > 200, "the blob should show beside the board"
    err = np.abs(half[29:] - full[29:])
    assert err.max() < 0.03 and float(np.sqrt(np.mean(err ** 2))) < 0.01, (err.max(), np.sqrt(np.mean(err ** 2)))
    # a ray per block, plus the pixels of the two columns beside the board's edge, which
    # march their own rays because the blocks around them see the board
    assert marched_half <= marched_full / 4 + 2 * res[1], (marched_half, marched_full)
