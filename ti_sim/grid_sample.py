"""Trilinear lookup in a grid of samples, for the dust fluid and the dust renderer."""
import taichi as ti


@ti.func
def trilinear(field: ti.template(), comp: ti.template(), c, size):
    """`field` (component `comp` of a vector field, or -1 for the whole sample) interpolated
    trilinearly at continuous sample index c (sample I sits at c = I), clamped to the samples
    [0, size - 1] per axis (zero gradient beyond; size >= 2). Returns (value, lo, hi), where
    lo and hi are the smallest and largest of the 8 samples it read (for clamping)."""
    c = ti.math.clamp(c, 0.0, ti.cast(size - 1, ti.f32))
    base = ti.math.clamp(ti.cast(ti.floor(c), ti.i32), 0, size - 2)
    frac = c - ti.cast(base, ti.f32)
    lo = _sample(field, comp, base)
    hi = lo
    value = _weight(frac, 0, 0, 0) * lo
    for o in ti.static(ti.grouped(ti.ndrange(2, 2, 2))):
        if ti.static(o[0] + o[1] + o[2] > 0):  # the first sample started the sums
            sample = _sample(field, comp, base + o)
            value += _weight(frac, o[0], o[1], o[2]) * sample
            lo = ti.min(lo, sample)
            hi = ti.max(hi, sample)
    return value, lo, hi


@ti.func
def _weight(frac, o0: ti.template(), o1: ti.template(), o2: ti.template()):
    """The stencil weight of sample base + (o0, o1, o2)."""
    w = 1.0
    for a, o in ti.static(enumerate((o0, o1, o2))):
        w *= frac[a] if o == 1 else 1.0 - frac[a]
    return w


@ti.func
def _sample(field: ti.template(), comp: ti.template(), I):
    if ti.static(comp < 0):
        return field[I]
    else:
        return field[I][comp]
