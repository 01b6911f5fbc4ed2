"""Crushing by stored strain energy (the second simulation scale): Rittinger's law gives the top
size x_max of the product, Gaudin-Schuhmann gives the size distribution.

Rittinger: crushing with energy E creates new surface E / gamma (gamma: the material's
effective surface energy, J/m^2). A Gaudin-Schuhmann product of volume V with cumulative mass
fraction P(x) = (x / x_max)^m between the finest size x_min and x_max has surface
    A(x_max) = 6 V S(x_max),  S(x) = m / x^m * integral_{x_min}^{x} y^(m-2) dy
(cube-like pieces: a piece of size y has 6 / y of surface per volume). An element of size d
(cube root of its cell volume) has surface 6 V / d, so the product satisfies
    S(x_max) = 1 / d + E / (6 V gamma),
and the element is crushed when x_max < d, i.e. when E exceeds
    E_crush = 6 V gamma (S(d) - 1 / d).
More energy always gives a smaller x_max (S falls monotonically).
"""
import math

import numpy as np
import taichi as ti


def surface_per_volume(x, m, x_min):
    """S(x) of the module docstring (1/m), numpy or float."""
    x = np.asarray(x, np.float64)
    if abs(m - 1.0) < 1e-9:
        return np.log(x / x_min) / x
    return m / (m - 1.0) * (x ** (m - 1.0) - x_min ** (m - 1.0)) / x ** m


def crush_energy(volumes, m, x_min, gamma):
    """Energy (J) above which each element (cell volume V, size d = V^(1/3)) is crushed."""
    d = np.cbrt(np.asarray(volumes, np.float64))
    return 6.0 * volumes * gamma * (surface_per_volume(d, m, x_min) - 1.0 / d)


def top_size(energy, volume, m, x_min, gamma):
    """Host reference of x_max (m) for stored energy (J): bisection of S(x) = target."""
    d = math.cbrt(volume)
    target = 1.0 / d + energy / (6.0 * volume * gamma)
    lo, hi = math.log(x_min), math.log(d)
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        if surface_per_volume(math.exp(mid), m, x_min) > target:
            lo = mid
        else:
            hi = mid
    return math.exp(0.5 * (lo + hi))


@ti.func
def surface_per_volume_ti(x, m, x_min):
    s = ti.log(x / x_min) / x
    if ti.abs(m - 1.0) > 1e-6:
        s = m / (m - 1.0) * (ti.pow(x, m - 1.0) - ti.pow(x_min, m - 1.0)) / ti.pow(x, m)
    return s


@ti.func
def top_size_ti(energy, volume, size, m, x_min, gamma):
    """x_max (m) of an element of cell volume `volume` and size `size` crushed by `energy`."""
    target = 1.0 / size + energy / (6.0 * volume * gamma)
    lo, hi = ti.log(x_min), ti.log(size)
    for _ in range(32):  # bisection in log size: 2^-32 of the range is far below float32
        mid = 0.5 * (lo + hi)
        if surface_per_volume_ti(ti.exp(mid), m, x_min) > target:
            lo = mid
        else:
            hi = mid
    return ti.exp(0.5 * (lo + hi))


@ti.func
def piece_size_ti(u, m, x_dust, x_max):
    a = m - 3.0
    x = x_dust * ti.pow(x_max / x_dust, u)
    if ti.abs(a) > 1e-6:
        x = ti.pow(ti.pow(x_dust, a) + u * (ti.pow(x_max, a) - ti.pow(x_dust, a)), 1.0 / a)
    return x


@ti.func
def hash_uniform(a, b, c):
    """Deterministic uniform in (0, 1) from three integers (a PCG-style integer hash), so a
    crushed element's pieces do not depend on thread order."""
    h = ti.u32(a) * ti.u32(747796405) + ti.u32(b) * ti.u32(2891336453) + ti.u32(c) * ti.u32(277803737) + ti.u32(1)
    h = ((h >> ((h >> ti.u32(28)) + ti.u32(4))) ^ h) * ti.u32(277803737)
    h = (h >> ti.u32(22)) ^ h
    return (ti.f32(h >> ti.u32(8)) + 0.5) / 16777216.0
