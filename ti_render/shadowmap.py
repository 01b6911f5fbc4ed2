"""Shadow-map lookup shared by the key light's map (raster) and the spotlight's map."""
import taichi as ti


@ti.func
def bilinear_lit(depth_bits: ti.template(), res: ti.template(), x, y, ref):
    """Lit fraction at texel coordinates (x, y) for a receiver at depth `ref`: the four
    surrounding depth comparisons (depths stored as float bits in int32) weighted bilinearly,
    so occlusion varies smoothly between texels instead of stepping. Outside the map is lit."""
    u = x - 0.5
    v = y - 0.5
    i0 = ti.cast(ti.floor(u), ti.i32)
    j0 = ti.cast(ti.floor(v), ti.i32)
    fu = u - i0
    fv = v - j0
    lit = 0.0
    for di, dj in ti.static(ti.ndrange(2, 2)):
        i = i0 + di
        j = j0 + dj
        visible = 1.0
        if 0 <= i < res and 0 <= j < res:
            visible = ti.select(ref <= ti.bit_cast(depth_bits[i, j], ti.f32), 1.0, 0.0)
        wu = fu if ti.static(di == 1) else 1.0 - fu
        wv = fv if ti.static(dj == 1) else 1.0 - fv
        lit += wu * wv * visible
    return lit
