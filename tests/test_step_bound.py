"""The spectral stable step bound (ti_sim/step_bound.py) against independent computations.

- The linearised network is the bond law's own: for a small random displacement and rotation
  of every element, 1/2 x.Kx equals the elastic energy that the solver's bond stage
  (bonds.bond_response) computes, to the cubic terms the linearisation drops.
- lambda_max(dt^2 K + 2 dt C) <= 4 is the update's exact stability limit: the amplification
  matrix of symplectic Euler with explicit damping (w += -dt (K y + C w), y += dt w, in
  mass-normalised coordinates y = M^1/2 x), built densely, has spectral radius at most 1 just
  below the spectral step and above 1 just above it.
- The iteration finds the step of a dense eigenvalue solve, certified from below, and the
  spectral step is never below Gershgorin's for the same bonds and ground.
"""
import numpy as np
import pytest

from ti_sim import bonds as bondlib
from ti_sim import step_bound
from ti_sim.config import MaterialConfig, SolverConfig
from ti_sim.fields import read_fields, write_fields
from ti_sim.world import World

from .bodies import lattice


def network(material=MaterialConfig(), shape=(3, 2, 2), spacing=0.05, anchored=None):
    body = lattice(shape, spacing)
    mass, inertia = bondlib.element_mass_properties(body.volumes, material.density)
    consts = bondlib.bond_constants(body, material, mass, inertia)
    free = np.ones(len(mass), bool) if anchored is None else ~anchored
    k, c = step_bound.bond_network_matrices(body, consts, mass, inertia, free)
    ground = tuple(g[free] for g in step_bound.ground_terms(body, mass, material, True))
    return body, mass, inertia, consts, free, k, c, ground


def with_ground(k, c, ground):
    on_translations = lambda g: np.diag(np.stack([g, g, g, 0 * g, 0 * g, 0 * g], 1).ravel())
    return k.toarray() + on_translations(ground[0]), c.toarray() + on_translations(ground[1])


def dense_limit(k, c):
    """Bisection of lambda_max(dt^2 K + 2 dt C) = 4 with dense eigenvalues."""
    lo, hi = 0.0, 1.0
    while np.linalg.eigvalsh(hi * hi * k + 2.0 * hi * c).max() <= 4.0:
        hi *= 2.0
    for _ in range(80):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if np.linalg.eigvalsh(mid * mid * k + 2.0 * mid * c).max() <= 4.0 else (lo, mid)
    return lo


def spectral_radius(k, c, dt):
    eye = np.eye(len(k))
    update = np.block([[eye - dt * c, -dt * k], [dt * (eye - dt * c), eye - dt * dt * k]])
    return np.abs(np.linalg.eigvals(update)).max()


def test_linearised_energy_is_the_bond_stage_energy(cpu):
    material = MaterialConfig()
    body, mass, inertia, consts, free, k, _, _ = network(material)
    world = World(body, material, SolverConfig(ground=False))
    rng = np.random.default_rng(3)
    n, spacing = world.n_elements, 0.05
    u = 1e-4 * spacing * rng.standard_normal((n, 3))
    theta = 1e-4 * rng.standard_normal((n, 3))
    angle = np.linalg.norm(theta, axis=1, keepdims=True)
    q = np.concatenate([np.cos(0.5 * angle), np.sin(0.5 * angle) * theta / angle], 1)
    write_fields(world.state, {"u": u.astype(np.float32), "q": q.astype(np.float32)}, names=("u", "q"))
    world.integrator.run_stage("bonds", 0.0, 0.0)
    measured = float(read_fields(world.state, names=("bond_energy",))["bond_energy"][:world.n_bonds].sum(dtype=np.float64))
    x = np.concatenate([u, theta], 1).ravel() * np.sqrt(np.repeat(np.stack([mass, inertia], 1), 3, 1).ravel())
    expected = 0.5 * x @ (k @ x)
    assert measured == pytest.approx(expected, rel=1e-2), (measured, expected)


@pytest.mark.parametrize("changes", [{}, {"bond_damping_ratio": 0.0}, {"bond_damping_ratio": 1.0},
                                     {"shear_ratio": 4.0}, {"restitution": 0.05}],
                         ids=["default", "undamped", "critically damped bonds", "shear 4", "e 0.05"])
def test_spectral_step_is_the_exact_limit_of_the_update(changes):
    material = MaterialConfig(**changes)
    anchored = np.zeros(12, bool)
    anchored[:2] = True  # Dirichlet rows too
    body, mass, inertia, consts, free, k, c, ground = network(material, anchored=anchored)
    dt, omega, gamma = step_bound.bond_network_step(k, c, *ground)
    k_full, c_full = with_ground(k, c, ground)
    exact = dense_limit(k_full, c_full)
    assert (1.0 - step_bound.SPECTRAL_TOLERANCE) * exact <= dt <= exact * (1.0 + 1e-9), (dt, exact)
    assert spectral_radius(k_full, c_full, 0.999 * exact) <= 1.0 + 1e-9
    assert spectral_radius(k_full, c_full, 1.01 * exact) > 1.0 + 1e-6
    assert float(step_bound.stable_step(omega, gamma)) == pytest.approx(dt, rel=2e-3), "the mode that sets it"
    g_omega, g_gamma = step_bound.gershgorin_limits(body, consts, mass, inertia, material)
    assert dt >= float(step_bound.stable_step(g_omega, g_gamma))


def test_worlds_take_the_bound_they_are_given(cpu):
    body = lattice((4, 2, 2), 0.05)
    spectral = World(body, MaterialConfig(), SolverConfig(step_bound="spectral"))
    gershgorin = World(body, MaterialConfig(), SolverConfig())
    half = World(body, MaterialConfig(), SolverConfig(step_bound="spectral", dt_safety=0.5))
    assert spectral.dt_limit > gershgorin.dt_limit == gershgorin.dt_max
    assert half.dt_max == 0.5 * half.dt_limit == 0.5 * spectral.dt_limit
