"""Trilinear lookup in a grid of samples, for the dust fluid and the dust renderer."""
import taichi as ti


@ti.func
def trilinear(field: ti.template(), comp: ti.template(), c, size):
    """`field` (component `comp` of a vector field, or -1 for the whole sample) interpolated
    trilinearly at continuous sample index c (sample I sits at c = I), clamped to the samples
    [0, size - 1] per axis (zero gradient beyond; size >= 2). Returns (value, lo, hi), where
    lo and hi are the smallest and largest of the 8 samples it read (for clamping).

    The 8 corners are a run-time loop, not one unrolled at compile time: Taichi's front end
    transforms a function's body again at every call site and every unrolled copy (in every
    process, the offline cache notwithstanding), and the dust kernels call this ~30 times.
    LLVM unrolls the loop again; corner k is base + (k >> 2, (k >> 1) & 1, k & 1), the order
    of ti.ndrange(2, 2, 2), so the sums are the same floats in the same order."""
    c = ti.math.clamp(c, 0.0, ti.cast(size - 1, ti.f32))
    base = ti.math.clamp(ti.cast(ti.floor(c), ti.i32), 0, size - 2)
    frac = c - ti.cast(base, ti.f32)
    lo = _sample(field, comp, base)
    hi = lo
    value = (1.0 - frac[0]) * (1.0 - frac[1]) * (1.0 - frac[2]) * lo
    for k in range(1, 8):  # the first corner started the sums
        o = ti.Vector([k >> 2, (k >> 1) & 1, k & 1])
        w = ti.select(o[0] == 1, frac[0], 1.0 - frac[0])
        w *= ti.select(o[1] == 1, frac[1], 1.0 - frac[1])
        w *= ti.select(o[2] == 1, frac[2], 1.0 - frac[2])
        sample = _sample(field, comp, base + o)
        value += w * sample
        lo = ti.min(lo, sample)
        hi = ti.max(hi, sample)
    return value, lo, hi


@ti.func
def _sample(field: ti.template(), comp: ti.template(), I):
    if ti.static(comp < 0):
        return field[I]
    else:
        return field[I][comp]
