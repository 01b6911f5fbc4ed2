"""Dust grid fluid: projection residual, MacCormack advection, mass ledger, solid coupling and
buoyancy, checked against closed forms and invariants (ti_sim/dust.py)."""
import dataclasses
import math

import numpy as np
import pytest
import taichi as ti

from ti_sim.config import DustConfig, MaterialConfig, SolverConfig
from ti_sim.dust import DustGrid
from ti_sim.world import World

from .bodies import spheres

QUIET = dict(buoyancy=0.0, vorticity=0.0, dissipation=0.0, velocity_damping=0.0)
DT = 1.0 / 60.0

# Measured on a 16^3 closed box with a unit-normal random face velocity (seed 0), 200
# iterations from phi = 0: RBGS reaches ~1.4e-4 of the initial max |div|, Jacobi ~1.4e-2 (plain
# Jacobi barely damps the checkerboard mode of the 7-point Laplacian, whose residual is large).
RBGS_TOLERANCE_200 = 1e-3
JACOBI_TOLERANCE_200 = 3e-2


@ti.kernel
def deposit(grid: ti.template(), position: ti.types.vector(3, ti.f32), mass: ti.f32,
            velocity: ti.types.vector(3, ti.f32)):
    grid.deposit(position, mass, velocity)


@ti.kernel
def probe_velocity(grid: ti.template(), p: ti.types.vector(3, ti.f32)) -> ti.types.vector(3, ti.f32):
    return grid.velocity_at(p)


def random_field(grid, seed=0):
    rng = np.random.default_rng(seed)
    grid.velocity.from_numpy(rng.standard_normal(grid.velocity.shape + (3,)).astype(np.float32))


def gaussian_blob(grid, centre, sigma, peak=1.0):
    axes = [grid.lower[a] + (np.arange(grid.dims[a]) + 0.5) * grid.h for a in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    r2 = (x - centre[0]) ** 2 + (y - centre[1]) ** 2 + (z - centre[2]) ** 2
    grid.density.from_numpy((peak * np.exp(-r2 / (2 * sigma ** 2))).astype(np.float32))
    return axes


def centre_of_mass(grid):
    rho = grid.density.to_numpy().astype(np.float64)
    axes = [grid.lower[a] + (np.arange(grid.dims[a]) + 0.5) * grid.h for a in range(3)]
    x, y, z = np.meshgrid(*axes, indexing="ij")
    m = rho.sum()
    return np.array([(rho * x).sum(), (rho * y).sum(), (rho * z).sum()]) / m


def test_domain_and_cells(cpu):
    grid = DustGrid(DustConfig(resolution=20), [-1.0, 0.0, -0.5], [1.0, 1.0, 0.5])
    assert grid.h == pytest.approx(0.1)
    assert grid.dims == (20, 10, 10)
    assert not grid.has_dust()
    deposit(grid, ti.Vector([5.0, 0.05, 0.0]), 0.25, ti.Vector([1.0, 0.0, 0.0]))  # clamped in
    assert grid.has_dust()
    assert grid.source_mass.to_numpy()[19, 0, 5] == pytest.approx(0.25)
    grid.step(DT)
    ledger = grid.mass_balance()  # it sits in the +x boundary cell moving out: some leaves
    assert ledger["injected"] == pytest.approx(0.25)
    assert 0.0 < ledger["outflow"] < 0.25 and ledger["dissipated"] > 0.0
    assert ledger["total"] == pytest.approx(0.25 - ledger["outflow"] - ledger["dissipated"], rel=1e-4)


def test_projection_closed_box(arch):
    grid = DustGrid(DustConfig(resolution=16), [0, 0, 0], [1, 1, 1], closed=True)
    residual = {}
    for solver in ("jacobi", "rbgs"):
        random_field(grid)
        grid.project(200, solver, reset_pressure=True)
        residual[solver] = grid.last_residual
        assert grid.divergence_before > 10.0
        assert grid.divergence_after == pytest.approx(grid.last_residual * grid.divergence_before,
                                                      rel=1e-4)
    assert residual["rbgs"] < RBGS_TOLERANCE_200, residual
    assert residual["jacobi"] < JACOBI_TOLERANCE_200, residual
    assert residual["rbgs"] < 0.5 * residual["jacobi"], residual  # Gauss-Seidel converges faster
    # closed box: the walls' normal velocities are zero after projection
    u = grid.velocity.to_numpy()
    n = grid.dims
    assert np.abs(u[0, :n[1], :n[2], 0]).max() == 0 and np.abs(u[n[0], :n[1], :n[2], 0]).max() == 0
    assert np.abs(u[:n[0], 0, :n[2], 1]).max() == 0 and np.abs(u[:n[0], :n[1], n[2], 2]).max() == 0


def test_residual_falls_with_iterations(arch):
    grid = DustGrid(DustConfig(resolution=16), [0, 0, 0], [1, 1, 1], closed=True)
    for solver in ("jacobi", "rbgs"):
        residuals = []
        # 41: RBGS runs 4 iterations per kernel launch, the 41st on its own
        for iterations in (20, 40, 41, 80):
            random_field(grid)
            grid.project(iterations, solver, reset_pressure=True)
            residuals.append(grid.last_residual)
        assert residuals[0] > residuals[1] > residuals[2] > residuals[3] > 0.0, (solver, residuals)


def test_advection_moves_blob_without_new_extrema(cpu):
    grid = DustGrid(DustConfig(resolution=32, **QUIET), [0, 0, 0], [1, 1, 1], conserve_mass=False)
    speed = 0.5
    gaussian_blob(grid, (0.3, 0.5, 0.5), 0.06)
    u = np.zeros(grid.velocity.shape + (3,), np.float32)
    u[..., 0] = speed  # uniform: divergence-free, so the projection leaves it alone
    grid.velocity.from_numpy(u)
    start = centre_of_mass(grid)
    peak = grid.density.to_numpy().max()
    frames = 30
    for _ in range(frames):
        grid.step(DT)
        rho = grid.density.to_numpy()
        assert rho.min() >= 0.0
        assert rho.max() <= peak * (1 + 1e-6)  # clamping: no new extrema
    moved = centre_of_mass(grid) - start
    expected = np.array([speed * frames * DT, 0.0, 0.0])
    assert np.abs(moved - expected).max() < 0.5 * grid.h, (moved, expected)
    # the blob is not smeared away: MacCormack keeps most of the peak
    assert grid.density.to_numpy().max() > 0.7 * peak


def test_mass_balance_closed_box(cpu):
    """No outflow: total == deposited * exp(-d t) (d = 0: conserved), with the air moving."""
    grid = DustGrid(DustConfig(resolution=16), [0, 0, 0], [1, 1, 1], closed=True)
    for dissipation in (0.0, 0.6):  # one grid (one compile): the rates are kernel arguments
        grid.config = dataclasses.replace(grid.config, buoyancy=2.0, vorticity=2.0,
                                          dissipation=dissipation, velocity_damping=0.1)
        grid.clear()
        deposited = 0.5
        deposit(grid, ti.Vector([0.4, 0.3, 0.5]), deposited, ti.Vector([1.5, 0.5, 0.0]))
        frames = 100
        for _ in range(frames):
            grid.step(DT)
        expected = deposited * math.exp(-dissipation * frames * DT)
        ledger = grid.mass_balance()
        assert ledger["total"] == pytest.approx(expected, rel=1e-2), ledger
        assert ledger["total"] == pytest.approx(ledger["injected"] - ledger["dissipated"], rel=1e-3)
        assert ledger["outflow"] == 0.0
        assert grid.density.to_numpy().min() >= 0.0
        assert np.abs(grid.velocity.to_numpy()).max() > 0.01  # the dust did move


def test_haze_room_starts_full_and_balances(cpu):
    """A room (all faces walls) holding haze: the initial mass is haze * volume, booked as
    injected, conserved but for settling while the air is stirred, and restored by clear()."""
    config = DustConfig(resolution=16, room=True, haze=0.2, dissipation=0.1, buoyancy=0.0)
    grid = DustGrid(config, [0, 0, 0], [1, 1, 1], closed=config.room)
    initial = 0.2 * math.prod(grid.dims) * grid.cell_volume
    assert grid.has_dust()
    assert grid.mass_balance()["total"] == pytest.approx(initial, rel=1e-4)  # float32 sum
    deposit(grid, ti.Vector([0.5, 0.3, 0.5]), 0.1, ti.Vector([2.0, 1.0, 0.0]))
    for _ in range(40):
        grid.step(DT)
    ledger = grid.mass_balance()
    assert ledger["injected"] == pytest.approx(initial + 0.1, rel=1e-4)
    assert ledger["outflow"] == 0.0
    assert ledger["total"] == pytest.approx(ledger["injected"] - ledger["dissipated"], rel=1e-3)
    grid.clear()
    assert np.allclose(grid.density.to_numpy(), 0.2)
    assert grid.mass_balance()["injected"] == pytest.approx(initial, rel=1e-5)


def test_mass_balance_with_outflow(cpu):
    """Dust blown across the open +x face: total == injected - dissipated - outflow."""
    config = DustConfig(resolution=16, buoyancy=0.0, vorticity=0.0, dissipation=0.2,
                        velocity_damping=0.0)
    grid = DustGrid(config, [0, 0, 0], [1, 1, 1])
    u = np.zeros(grid.velocity.shape + (3,), np.float32)
    u[..., 0] = 2.0
    grid.velocity.from_numpy(u)
    deposit(grid, ti.Vector([0.7, 0.5, 0.5]), 1.0, ti.Vector([2.0, 0.0, 0.0]))
    for _ in range(30):
        grid.step(DT)
    ledger = grid.mass_balance()
    assert ledger["outflow"] > 0.3, ledger
    balance = ledger["injected"] - ledger["dissipated"] - ledger["outflow"]
    assert ledger["total"] == pytest.approx(balance, abs=1e-3), ledger


def test_moving_solid_pushes_air(cpu):
    grid = DustGrid(DustConfig(resolution=16, **QUIET), [0, 0, 0], [1, 1, 1])
    world = World(spheres([[0.5, 0.5, 0.5]], 0.2), MaterialConfig(),
                  SolverConfig(gravity=(0.0, 0.0, 0.0), ground=False))
    speed = 2.0
    world.set_state(v=np.array([[speed, 0.0, 0.0]], np.float32))
    grid.mark_solids(world)
    grid.mark_solids(world)  # same World object: same compiled kernel, same result
    solid = grid.solid.to_numpy()
    assert solid.sum() > 0 and solid.max() == 1
    assert np.allclose(grid.solid_velocity.to_numpy()[solid > 0], [speed, 0.0, 0.0])
    grid.step(DT)
    ahead = probe_velocity(grid, ti.Vector([0.5 + 0.2 + 1.5 * grid.h, 0.5, 0.5]))
    behind = probe_velocity(grid, ti.Vector([0.5 - 0.2 - 1.5 * grid.h, 0.5, 0.5]))
    assert ahead[0] > 0.2 * speed and behind[0] > 0.2 * speed, (ahead, behind)
    assert grid.last_residual < 0.05


def test_buoyancy_lifts_blob(cpu):
    com_y = {}
    grid = DustGrid(DustConfig(resolution=16, **QUIET), [0, 0, 0], [1, 1, 1], closed=True)
    for buoyancy in (0.0, 4.0):
        grid.config = dataclasses.replace(grid.config, buoyancy=buoyancy)
        grid.clear()
        gaussian_blob(grid, (0.5, 0.3, 0.5), 0.08, peak=1.0)
        for _ in range(30):
            grid.step(DT)
        com_y[buoyancy] = centre_of_mass(grid)[1]
    assert com_y[0.0] == pytest.approx(0.3, abs=1e-3)
    assert com_y[4.0] > 0.3 + 0.05, com_y
