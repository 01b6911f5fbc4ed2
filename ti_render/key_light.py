"""The dust's shadowing of the key light: the light transmittance of every cell of a
DustGrid towards a directional light, swept slice by slice along the light's dominant axis
from the lit face inwards, each slice from those already done (bilinearly, trapezoid rule on
the density), so the pass costs O(cells * light_stride). VolumeRenderer reads
`transmittance` trilinearly at its samples.
"""
import numpy as np
import taichi as ti

from ti_sim.dispatch import on_cpu

f32, i32 = ti.f32, ti.i32
vec3 = ti.types.vector(3, f32)
ivec3 = ti.types.vector(3, i32)


@ti.data_oriented
class KeyLightSweep:
    """`transmittance` (the grid's dims, cell centres) towards the key light after `sweep(l)`;
    config: the VolumeConfig (extinction, density_scale, light_stride)."""

    def __init__(self, grid, config):
        self.grid, self.config = grid, config
        self.h = float(grid.h)
        self.dims = tuple(int(d) for d in grid.dims)
        self.transmittance = ti.field(f32, self.dims)

    @ti.func
    def _slice_lerp(self, k: ti.template(), s, fi, fj):
        """(light transmittance, density) bilinear at in-slice point (fi, fj) (cell-centre
        units) of slice s along axis k; points outside the grid are clean lit air (1, 0)."""
        a1 = ti.static((k + 1) % 3)
        a2 = ti.static((k + 2) % 3)
        T, rho = 1.0, 0.0
        if 0 <= s < ti.static(self.dims[k]):
            i0 = ti.cast(ti.floor(fi), i32)
            j0 = ti.cast(ti.floor(fj), i32)
            wi = fi - i0
            wj = fj - j0
            T = 0.0
            for di, dj in ti.static(ti.ndrange(2, 2)):
                w = (wi if di == 1 else 1.0 - wi) * (wj if dj == 1 else 1.0 - wj)
                ii, jj = i0 + di, j0 + dj
                if 0 <= ii < ti.static(self.dims[a1]) and 0 <= jj < ti.static(self.dims[a2]):
                    c = ivec3(0)
                    c[k], c[a1], c[a2] = s, ii, jj
                    T += w * self.transmittance[c]
                    rho += w * self.grid.density[c]
                else:
                    T += w
        return T, ti.static(self.config.density_scale) * rho

    @ti.func
    def _cell(self, l, k: ti.template(), s, step, i, j):
        """Light transmittance of the cell at index s along axis k and (i, j) across it:
        march m = config.light_stride slices towards the light (ds = h / |l_k| per slice,
        trapezoid rule on the density where the ray crosses each slice) and multiply by the
        transmittance already swept at the slice where it stops. Light enters through the
        grid's faces with T = 1."""
        a1 = ti.static((k + 1) % 3)
        a2 = ti.static((k + 2) % 3)
        m = ti.static(self.config.light_stride)
        lk = ti.abs(l[k])
        ds = ti.static(self.h) / lk
        c = ivec3(0)
        c[k], c[a1], c[a2] = s, i, j
        rho = ti.static(self.config.density_scale) * self.grid.density[c]
        tau = 0.0
        T_end = 1.0
        for n in ti.static(range(1, m + 1)):
            T_n, rho_n = self._slice_lerp(k, s + n * step, i + n * l[a1] / lk, j + n * l[a2] / lk)
            tau += 0.5 * (rho + rho_n) * ds
            rho = rho_n
            T_end = T_n
        self.transmittance[c] = T_end * ti.exp(-ti.static(self.config.extinction) * tau)

    @ti.kernel
    def _light_slice(self, l: vec3, k: ti.template(), s: i32, step: i32):
        """Slice s's cells, in parallel."""
        for i, j in ti.ndrange(ti.static(self.dims[(k + 1) % 3]), ti.static(self.dims[(k + 2) % 3])):
            self._cell(l, k, s, step, i, j)

    @ti.kernel
    def _light_sweep_serial(self, l: vec3, k: ti.template(), step: i32):
        """Every slice, lit face first, in one serial loop: the same cells in the same order
        as the slice kernels, so the same bits (fast math is off on the CPU)."""
        n = ti.static(self.dims[k])
        ti.loop_config(serialize=True)
        for r in range(n):
            s = ti.select(step > 0, n - 1 - r, r)
            for i, j in ti.ndrange(ti.static(self.dims[(k + 1) % 3]), ti.static(self.dims[(k + 2) % 3])):
                self._cell(l, k, s, step, i, j)

    def sweep(self, l, per_slice: bool | None = None):
        """Per-cell transmittance of the dust towards the key light: one sweep of slices
        along the light's dominant axis, from the lit face inwards, each slice from those
        already done (O(cells * light_stride), where marching from every cell to the
        boundary would be O(cells * cells per side)). On the CPU the sweep is one serial
        kernel: a launch from Python costs 45-90 us on two cores, more than a slice's cells
        take (a parallel kernel per slice made the wall's sweep 2.8 ms, of which 0.7 was
        work); a GPU launches a parallel kernel per slice. per_slice: that choice made by
        the caller (None: by the backend); both give the same bits."""
        k = int(np.argmax(np.abs(l)))
        step = 1 if l[k] > 0 else -1
        lv = vec3(*l)
        if per_slice is None:
            per_slice = not on_cpu()
        if not per_slice:
            self._light_sweep_serial(lv, k, step)
            return
        order = range(self.dims[k] - 1, -1, -1) if step > 0 else range(self.dims[k])
        for s in order:
            self._light_slice(lv, k, s, step)
