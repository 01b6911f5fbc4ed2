"""Frozen, validated configuration for the EDEM solver, in SI units.

Every field has its unit in the docstring; `__post_init__` rejects a bad value with one
sentence naming the field, the value and what is allowed (ConfigError).
"""
from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass


class ConfigError(ValueError):
    """A user-facing configuration error; its message is one sentence."""


class SimulationError(RuntimeError):
    """The simulation left the finite numbers (an unstable step, a violent input); its message
    is one sentence naming the first element, projectile or debris piece affected."""


def _positive(owner: str, name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ConfigError(f"{owner}.{name} must be a positive finite number, got {value!r}.")


def _in_range(owner: str, name: str, value: float, lo: float, hi: float,
              lo_open: bool = False, hi_open: bool = False) -> None:
    ok = isinstance(value, (int, float)) and math.isfinite(value)
    ok = ok and (value > lo if lo_open else value >= lo) and (value < hi if hi_open else value <= hi)
    if not ok:
        left, right = "(" if lo_open else "[", ")" if hi_open else "]"
        raise ConfigError(f"{owner}.{name} must lie in {left}{lo}, {hi}{right}, got {value!r}.")


CONTACT_LAWS = ("linear", "hertz")


@dataclass(frozen=True)
class MaterialConfig:
    """Bulk material of an object made of bonded elements."""

    density: float = 2400.0
    """Mass density, kg/m^3. Element mass = density * volume of its clipped Voronoi cell."""
    youngs_modulus: float = 5.0e7
    """Young's modulus E, Pa. Bond normal stiffness k_n = E A / L (A: shared face area, L: centre
    distance). Real concrete is ~30 GPa; interactive scenes use a softer value so that the
    stable time step stays near 1e-4 s (the wave speed sqrt(E/density) sets the step)."""
    shear_ratio: float = 1.0
    """k_s / k_n, dimensionless. 1 makes the Voronoi spring network elastically uniform with
    Poisson's ratio ~0 (Bolander & Saito); twist stiffness uses the same ratio."""
    tensile_strain_limit: float = 2.0e-3
    """Bond breaks in tension when its stretch / rest length exceeds this (times the bond's p)."""
    shear_strain_limit: float = 8.0e-3
    """Bond breaks in shear when |shear offset| / rest length exceeds this (times p) without
    normal load; compression raises it (compressive_strength_ratio)."""
    bending_angle_limit: float = 0.04
    """Bond breaks in bending when the relative rotation about an axis across the bond exceeds
    this, rad (times p); compression raises it."""
    twist_angle_limit: float = 0.06
    """Bond breaks in twist when the relative rotation about the bond axis exceeds this, rad;
    compression raises it like the shear limit."""
    compressive_strength_ratio: float = 10.0
    """Uniaxial compressive over tensile strength of the Mohr-Coulomb envelope the bonds fail
    by, >= 1: it sets the envelope's friction, tan(phi) = (r - 1) / (2 sqrt r), by which
    compression raises the shear, twist and bending limits (bonds.failure_ratios). Brittle
    solids (concrete, rock, glass) are 8-15 times stronger in compression than in tension.
    The default limits are calibrated on a 3,000-element sphere (bench fracture): it rebounds
    below 2 m/s, and at 2.5-3 m/s breaks into n(m) ~ m^-2.0 with 2-7% of the mass in single
    elements."""
    bond_damping_ratio: float = 0.05
    """Viscous damping of each bond as a fraction of its critical damping (0 = elastic)."""
    restitution: float = 0.3
    """Coefficient of restitution of contacts (element-element, ground, projectile), in (0, 1]."""
    friction: float = 0.5
    """Coulomb friction coefficient of contacts, >= 0."""
    rolling_friction: float = 0.0
    """Rolling resistance mu_r of contacts, >= 0 (dimensionless): an elastic-plastic spring on the
    contacts' relative rotation that yields at a couple mu_r R F_n against rolling, R = r_i r_j
    / (r_i + r_j) (the radius against the ground), the model of type C in Ai, Chen, Rotter & Ooi
    (Powder Technology 206:269, 2011), where mu_r is the tangent of the steepest slope on which
    it holds a ball from rolling. A ball rolling on level ground then slows at mu_r g / (1 + I
    / (m r^2)) (5/7 mu_r g for a solid sphere) and stops. Spin about the contact normal yields
    at (2/3) mu mu_r R F_n, the Coulomb torque of a contact patch of radius mu_r R. Both stand
    for what spheres lack, the corners and faces of real fragments. 0 (the default): ideal
    spheres, which roll and spin on for ever."""
    contact_law: str = "linear"
    """"linear": a spring-dashpot softened to last 10 substeps, whose restitution is exact at
    the solver's step; "hertz": Hertz-Mindlin (no-slip), F_n = 4/3 E* sqrt(R* delta) delta,
    k_t = 8 G* sqrt(R* delta), damped as in Tsuji et al. (1992) for the restitution, at the
    material's own stiffness (contacts.ContactLaw). Fixed at build (it selects code)."""
    poisson_ratio: float = 0.25
    """Poisson's ratio nu, in [0, 0.5): E* and G* of the Hertz-Mindlin law (only there)."""

    def __post_init__(self):
        owner = "material"
        if self.contact_law not in CONTACT_LAWS:
            raise ConfigError(f"material.contact_law must be one of {', '.join(CONTACT_LAWS)}, got {self.contact_law!r}.")
        _in_range(owner, "poisson_ratio", self.poisson_ratio, 0.0, 0.5, hi_open=True)
        for name in ("density", "youngs_modulus", "shear_ratio", "tensile_strain_limit",
                     "shear_strain_limit", "bending_angle_limit", "twist_angle_limit"):
            _positive(owner, name, getattr(self, name))
        _in_range(owner, "compressive_strength_ratio", self.compressive_strength_ratio, 1.0, 1000.0)
        _in_range(owner, "bond_damping_ratio", self.bond_damping_ratio, 0.0, 1.0)
        _in_range(owner, "restitution", self.restitution, 0.0, 1.0, lo_open=True)
        _in_range(owner, "friction", self.friction, 0.0, 10.0)
        _in_range(owner, "rolling_friction", self.rolling_friction, 0.0, 10.0)

    @property
    def contact_damping_ratio(self) -> float:
        """Damping ratio zeta of the contacts (see restitution_damping_ratio)."""
        return restitution_damping_ratio(self.restitution)


def restitution_damping_ratio(restitution: float) -> float:
    """Damping ratio zeta of the linear spring-dashpot contact that gives `restitution`:
    e = exp(-pi zeta / sqrt(1 - zeta^2))  <=>  zeta = -ln e / sqrt(pi^2 + ln^2 e)."""
    log_e = math.log(restitution)
    return -log_e / math.sqrt(math.pi ** 2 + log_e ** 2)


STEP_BOUNDS = ("gershgorin", "spectral")


@dataclass(frozen=True)
class SolverConfig:
    """Time stepping, external fields and fixed capacities."""

    gravity: tuple = (0.0, -9.81, 0.0)
    """Gravitational acceleration, m/s^2 (y is up)."""
    dt: float | None = None
    """Substep, s. None: derived from the stiffest spring and lightest element
    (dt = dt_safety * the stable step bound). A value above the bound is refused."""
    dt_safety: float = 1.0
    """Fraction of the stable step bound used when dt is derived, in (0, 1]. On `wall` (bench
    accuracy) the default's impact stays within 6.2e-5 m (6.2e-4 of the spacing, first order
    in dt) of a run at dt/8; after fracture, paired over four 0.1 mm nudges of the ball, its
    broken-bond curve lies 1.5 times the nudges' own spread from that run and the other
    aggregates within it."""
    step_bound: str = "gershgorin"
    """How the stable step bound is found (ti_sim/step_bound.py). "gershgorin": row sums of
    the bond network's stiffness and damping, 1.4-1.7 times below the real limit. "spectral":
    the network's exact linear limit, from a few Lanczos solves at build (0.9 s at 4k elements,
    17 s at 64k, cached on disk): a 1.1-1.45 times larger step on the built-in scenes
    (wall: 200 substeps a frame against 276), always stable, but it is not the default because
    the update's energy error grows near the limit: undamped over 10,000 substeps, the energy
    test's lattice strays 2.05% at it against 0.40% at the Gershgorin step, bench stress's box
    13.8% against 4.5%."""
    global_damping: float = 0.0
    """Velocity damping rate, 1/s (0 for physics; >0 only for dynamic relaxation to statics)."""
    sleep_speed: float = 1.0e-3
    """An element whose speed (and spin times radius) stays below this, m/s, for sleep_time
    falls asleep: it is not integrated and its bonds to other sleepers are not evaluated. It
    wakes when a bonded or touching neighbour moves faster than this, a projectile touches
    it or a bond of it breaks. 0 turns sleeping off. Over sleep_time a steady acceleration
    above sleep_speed / sleep_time (0.01 m/s^2 by default) keeps an element awake, so a
    piece starting to tip over does not freeze."""
    sleep_time: float = 0.1
    """Seconds of calm before an element sleeps (see sleep_speed)."""
    ground: bool = True
    """Collide with the ground plane y = 0."""
    max_projectiles: int = 16
    """Capacity of the projectile pool (balls thrown by the scene or by clicks)."""
    cell_capacity: int = 32
    """Elements per hashed neighbour-grid cell; overflow is counted and reported."""
    neighbor_capacity: int = 32
    """Contact candidates per element (Verlet list); overflow is counted and reported."""
    break_log_capacity: int = 1 << 16
    """Broken bonds logged with mode, time and position (the count keeps going past it)."""

    def __post_init__(self):
        owner = "solver"
        if len(self.gravity) != 3 or not all(math.isfinite(g) for g in self.gravity):
            raise ConfigError(f"solver.gravity must be three finite numbers in m/s^2, got {self.gravity!r}.")
        if self.dt is not None:
            _positive(owner, "dt", self.dt)
        _in_range(owner, "dt_safety", self.dt_safety, 0.0, 1.0, lo_open=True)
        if self.step_bound not in STEP_BOUNDS:
            raise ConfigError(f"solver.step_bound must be one of {', '.join(STEP_BOUNDS)}, got {self.step_bound!r}.")
        _in_range(owner, "global_damping", self.global_damping, 0.0, 1e6)
        _in_range(owner, "sleep_speed", self.sleep_speed, 0.0, 1.0)
        _positive(owner, "sleep_time", self.sleep_time)
        for name in ("max_projectiles", "cell_capacity", "neighbor_capacity", "break_log_capacity"):
            value = getattr(self, name)
            if not (isinstance(value, int) and value >= 1):
                raise ConfigError(f"solver.{name} must be a positive integer, got {value!r}.")


@dataclass(frozen=True)
class Projectile:
    """A rigid ball thrown at `time` from `position` with `velocity`."""

    position: tuple
    """Start position, m."""
    velocity: tuple
    """Initial velocity, m/s."""
    radius: float = 0.25
    """Radius, m."""
    density: float = 7800.0
    """Density, kg/m^3 (steel by default); mass = density * 4/3 pi r^3."""
    time: float = 0.0
    """Simulated time at which it is thrown, s."""

    def __post_init__(self):
        _positive("projectile", "radius", self.radius)
        _positive("projectile", "density", self.density)
        _in_range("projectile", "time", self.time, 0.0, 1e9)
        for name in ("position", "velocity"):
            vec = getattr(self, name)
            if len(vec) != 3 or not all(math.isfinite(c) for c in vec):
                raise ConfigError(f"projectile.{name} must be three finite numbers, got {vec!r}.")

    @property
    def mass(self) -> float:
        return self.density * 4.0 / 3.0 * math.pi * self.radius ** 3


def replace(cfg, **changes):
    """dataclasses.replace that turns a bad field name into a ConfigError."""
    names = {f.name for f in dataclasses.fields(cfg)}
    unknown = sorted(set(changes) - names)
    if unknown:
        raise ConfigError(f"unknown {type(cfg).__name__} field {unknown[0]!r}; known: {', '.join(sorted(names))}.")
    return dataclasses.replace(cfg, **changes)


@dataclass(frozen=True)
class CrushConfig:
    """Crushing of elements by stored strain energy into debris and dust (the second
    simulation scale). Off when `enabled` is False: no debris pool, no crush stage."""

    enabled: bool = False
    surface_energy: float = 50.0
    """Rittinger's constant as an effective specific surface energy gamma, J/m^2: crushing
    with energy E creates E / gamma of new surface."""
    distribution_modulus: float = 0.8
    """Gaudin-Schuhmann modulus m of the cumulative mass fraction P(x) = (x / x_max)^m, > 0."""
    finest_size: float = 1.0e-5
    """Smallest particle the surface balance counts, m (the lower end of the GS law)."""
    dust_size: float = 0.01
    """Pieces smaller than this, m, become dust instead of debris particles."""
    debris_capacity: int = 200_000
    """Debris pool size; pieces that do not fit are merged into the dust (and counted)."""
    debris_drag: float = 2.0
    """Rate at which debris velocity relaxes toward the air (dust grid) velocity, 1/s."""
    sleep_speed: float = 0.05
    """Debris slower than this while resting on the ground falls asleep, m/s."""

    def __post_init__(self):
        owner = "crush"
        for name in ("surface_energy", "distribution_modulus", "finest_size", "dust_size"):
            _positive(owner, name, getattr(self, name))
        _in_range(owner, "debris_drag", self.debris_drag, 0.0, 1e4)
        _in_range(owner, "sleep_speed", self.sleep_speed, 0.0, 100.0)
        if self.finest_size >= self.dust_size:
            raise ConfigError(f"crush.finest_size ({self.finest_size} m) must be smaller than "
                              f"crush.dust_size ({self.dust_size} m).")
        if not (isinstance(self.debris_capacity, int) and self.debris_capacity >= 1):
            raise ConfigError(f"crush.debris_capacity must be a positive integer, got {self.debris_capacity!r}.")


@dataclass(frozen=True)
class DustConfig:
    """The dust grid fluid (the third simulation scale). Off when `enabled` is False: no grid is
    allocated and no dust stage is compiled."""

    enabled: bool = False
    resolution: int = 32
    """Cells along the longest side of the dust domain (cubic cells). 32 on the CPU: a frame
    costs ~45 ms there at 32^3 and ~190 ms at 64^3 (bench dust). Affordable, not converged
    (bench accuracy): against 64^3 a 32^3 grid puts 87% of a plume's mass in other 0.25 m
    blocks after 1 s (48^3: 74% at about 4x the cost), so the grid sets the look of the dust,
    not a converged answer."""
    padding: float = 1.5
    """Margin around the object's bounds, m, on each side (the ground is the bottom)."""
    height: float = 4.0
    """Height of the domain above the ground, m, at least."""
    pressure_iterations: int = 40
    """Iterations of the pressure solver per frame. 40 red-black sweeps (warm-started) leave
    max|div| at 9e-4 of its value before the projection at 32^3 and move 0.4% of the dust mass
    against 640 sweeps, 200x below the grid's own error (20: 1.2%; bench accuracy); the residual
    at a fixed count grows with the resolution, so raise both together."""
    pressure_solver: str = "rbgs"
    """'jacobi' or 'rbgs' (red-black Gauss-Seidel)."""
    buoyancy: float = 0.05
    """Upward acceleration per unit dust density over the ambient, m/s^2 per (kg/m^3); dust is
    heavier than air, so this is usually small or negative; warm dust rises."""
    vorticity: float = 2.0
    """Vorticity confinement strength epsilon (dimensionless, in cell units)."""
    dissipation: float = 0.2
    """Dust density lost per second as a fraction (settling out of the air), 1/s."""
    velocity_damping: float = 0.1
    """Air velocity lost per second as a fraction, 1/s."""
    dust_per_joule: float = 2.0e-5
    """Dust mass released per joule of bond energy released when a bond breaks, kg/J."""
    room: bool = False
    """Walls on every face of the domain (an indoor scene) instead of open sides and top."""
    haze: float = 0.0
    """Dust already in the air at the start, kg/m^3, uniform (a hazy room shows light shafts
    before anything breaks); booked as injected mass."""

    def __post_init__(self):
        owner = "dust"
        if not (isinstance(self.resolution, int) and 8 <= self.resolution <= 512):
            raise ConfigError(f"dust.resolution must be an integer in [8, 512], got {self.resolution!r}.")
        if not (isinstance(self.pressure_iterations, int) and self.pressure_iterations >= 1):
            raise ConfigError(f"dust.pressure_iterations must be a positive integer, got {self.pressure_iterations!r}.")
        if self.pressure_solver not in ("jacobi", "rbgs"):
            raise ConfigError(f"dust.pressure_solver must be 'jacobi' or 'rbgs', got {self.pressure_solver!r}.")
        for name in ("padding", "height"):
            _positive(owner, name, getattr(self, name))
        for name in ("vorticity", "dissipation", "velocity_damping", "dust_per_joule", "haze"):
            _in_range(owner, name, getattr(self, name), 0.0, 1e6)
        _in_range(owner, "buoyancy", self.buoyancy, -1e6, 1e6)


CONTROL_MODES = ("hierarchy", "flat", "none")


@dataclass(frozen=True)
class ControlConfig:
    """Where an object breaks: a brittleness map steering a hierarchy of spring strengths
    (ti_sim/control.py). `mode` 'none' ignores the map."""

    mode: str = "none"
    """'hierarchy' (p by the bond's level), 'flat' (p by the map colour directly) or 'none'."""
    map: str | None = None
    """Image file painted red = hard, blue = brittle (or greyscale = brittleness), projected
    along map_axis over the object's bounds; None takes the mesh's vertex colours or texture."""
    map_axis: str = "z"
    """Projection axis of the map: 'x', 'y' or 'z'."""
    p0: float = 0.4
    """Multiplier of the break limits of bonds cut at the coarsest level (h = 0)."""
    pH: float = 1.6
    """Multiplier at the finest level (h = H) and of bonds never separated."""
    exponent: float = 2.0
    """n in p = p0 + (pH - p0) (h / H)^n."""
    levels: int = 6
    """H, the depth of the hierarchy."""
    hard_cutoff: float = 0.35
    """Elements with brittleness below this are hard: hard groups are not split, and the
    measures count the hard regions they form."""

    def __post_init__(self):
        owner = "control"
        if self.mode not in CONTROL_MODES:
            raise ConfigError(f"control.mode must be one of {', '.join(CONTROL_MODES)}, got {self.mode!r}.")
        if self.map_axis not in ("x", "y", "z"):
            raise ConfigError(f"control.map_axis must be 'x', 'y' or 'z', got {self.map_axis!r}.")
        _positive(owner, "p0", self.p0)
        _positive(owner, "pH", self.pH)
        if self.p0 > self.pH:
            raise ConfigError(f"control.p0 must not exceed control.pH (coarse boundaries break "
                              f"first), got p0={self.p0!r} and pH={self.pH!r}.")
        _positive(owner, "exponent", self.exponent)
        if not (isinstance(self.levels, int) and 1 <= self.levels <= 24):
            raise ConfigError(f"control.levels must be an integer in [1, 24], got {self.levels!r}.")
        _in_range(owner, "hard_cutoff", self.hard_cutoff, 0.0, 1.0)
