"""The dust grid's pressure projection: walls and solid cells as boundary conditions, the
divergence, Jacobi or red-black Gauss-Seidel sweeps of the 7-point Poisson equation, the
gradient subtraction and the residual. A base of DustGrid (ti_sim/dust.py), which holds the
fields it works on (velocity, pressure, divergence, solid, solid_velocity)."""

import taichi as ti

f32, i32 = ti.f32, ti.i32

RBGS_ITERATIONS_PER_LAUNCH = 4
"""Red-black iterations run by one kernel launch, its 8 sweeps back to back on the device: on
the CPU a launch from Python costs about what a sweep of the scenes' grids does (40 iterations
a frame were 80 launches)."""


class PressureProjection:
    def project(self, iterations: int | None = None, solver: str | None = None,
                reset_pressure: bool = False):
        """Make the air divergence-free: set solid and wall faces, solve laplacian(phi) =
        div(u) with `iterations` sweeps of `solver` (config defaults; the previous frame's
        phi is the initial guess unless reset_pressure), subtract grad(phi). Sets
        self.last_residual = max|div| after / max|div| before over fluid cells."""
        iterations = self.config.pressure_iterations if iterations is None else int(iterations)
        solver = self.config.pressure_solver if solver is None else solver
        if solver not in ("jacobi", "rbgs"):
            raise ValueError(f"pressure solver must be 'jacobi' or 'rbgs', got {solver!r}")
        if reset_pressure:
            self.pressure.fill(0)
        self._enforce_boundaries()
        self._mark_stencil()
        self._compute_divergence(self.divergence_max_before)
        if solver == "rbgs":
            launches, rest = divmod(iterations, RBGS_ITERATIONS_PER_LAUNCH)
            for _ in range(launches):
                self._rbgs_iterations()
            for _ in range(rest):
                self._rbgs_sweep(0)
                self._rbgs_sweep(1)
        else:
            for it in range(iterations):
                if it % 2 == 0:
                    self._jacobi_sweep(self.pressure, self.pressure_next)
                else:
                    self._jacobi_sweep(self.pressure_next, self.pressure)
            if iterations % 2 == 1:
                self.pressure.copy_from(self.pressure_next)
        self._subtract_gradient()
        self._compute_divergence(self.divergence_max_after)
        self._residual_ratio()
        self.last_residual = float(self.residual[None])  # the one sync per frame

    # ------------------------------------------------------------------ kernels
    @ti.func
    def _blocked(self, c):
        """Whether cell index c (possibly outside) is a wall or solid: 1; open outside: 0 with
        outside=1; fluid: 0, 0. Returns (blocked, outside)."""
        blocked, outside = 0, 0
        if self._inside_cells(c):
            blocked = 1 if self.solid[c] > 0 else 0
        else:
            outside = 1
            for a in ti.static(range(3)):
                if c[a] < 0:
                    blocked = 1 if ti.static(self.closed_low[a]) else 0
                if c[a] >= ti.static(self.dims[a]):
                    blocked = 1 if ti.static(self.closed_high[a]) else 0
        return blocked, outside

    @ti.kernel
    def _enforce_boundaries(self):
        """Normal velocity on faces next to a wall (0) or a solid cell (the body's velocity;
        the mean when solids are on both sides). Tangential velocity is untouched: free slip."""
        for I in ti.grouped(self.velocity):
            for d in ti.static(range(3)):
                if self._face_valid(d, I):
                    a = I
                    a[d] -= 1
                    ba, oa = self._blocked(a)
                    bb, ob = self._blocked(I)
                    if ba == 1 or bb == 1:
                        v, n = 0.0, 0.0
                        if ba == 1:
                            if oa == 0:
                                v += self.solid_velocity[a][d]
                            n += 1.0
                        if bb == 1:
                            if ob == 0:
                                v += self.solid_velocity[I][d]
                            n += 1.0
                        self.velocity[I][d] = v / n

    @ti.kernel
    def _compute_divergence(self, out: ti.template()):
        """div u = sum_d (u_d(face c + e_d) - u_d(face c)) / h at fluid cells, 1/s (0 in solid
        cells); out = max |div|."""
        out[None] = 0.0
        for c in ti.grouped(self.density):
            div = 0.0
            if self.solid[c] == 0:
                for d in ti.static(range(3)):
                    f = c
                    f[d] += 1
                    div += self.velocity[f][d] - self.velocity[c][d]
                div *= ti.static(1.0 / self.h)
            self.divergence[c] = div
            ti.atomic_max(out[None], ti.abs(div))

    @ti.kernel
    def _mark_stencil(self):
        """Each cell's neighbours in its pressure row, once per projection (the solids stay
        put during it): bit n = 2 d + (1 if +e_d else 0) set when that neighbour is not
        blocked, bit 6 + n when it is also inside the grid (an open ghost has phi = 0). The
        sweeps then read one word instead of evaluating six boundary tests, which keeps the
        eight unrolled sweeps of a launch small to compile."""
        for c in ti.grouped(self.density):
            bits = 0
            for d in ti.static(range(3)):
                for side in ti.static(range(2)):
                    nb = c
                    nb[d] += 2 * side - 1
                    blocked, outside = self._blocked(nb)
                    if blocked == 0:
                        bits |= 1 << (2 * d + side)
                        if outside == 0:
                            bits |= 1 << (6 + 2 * d + side)
            self.stencil[c] = bits

    @ti.func
    def _relaxed(self, field: ti.template(), c):
        """phi_c solving the 7-point Poisson row sum_nb (phi_nb - phi_c) / h^2 = div_c, the
        sum over non-blocked neighbours (Neumann at walls and solids), open ghosts phi = 0;
        the neighbours in the order -x, +x, -y, +y, -z, +z (_mark_stencil's bits)."""
        bits = self.stencil[c]
        total, count = 0.0, 0.0
        for n in range(6):
            if (bits >> n) & 1:
                count += 1.0
                if (bits >> (6 + n)) & 1:
                    step = 2 * (n & 1) - 1
                    axis = n >> 1
                    nb = c + ti.Vector([ti.select(axis == 0, step, 0), ti.select(axis == 1, step, 0),
                                        ti.select(axis == 2, step, 0)])
                    total += field[nb]
        value = 0.0
        if count > 0.0:
            value = (total - ti.static(self.h * self.h) * self.divergence[c]) / count
        return value

    @ti.kernel
    def _jacobi_sweep(self, src: ti.template(), dst: ti.template()):
        for c in ti.grouped(self.density):
            value = 0.0
            if self.solid[c] == 0:
                value = self._relaxed(src, c)
            dst[c] = value

    @ti.func
    def _rbgs_colour(self, colour):
        # cells of one colour only read the other colour: the in-place update is race-free
        for c in ti.grouped(self.density):
            if (c[0] + c[1] + c[2]) % 2 == colour:
                value = 0.0
                if self.solid[c] == 0:
                    value = self._relaxed(self.pressure, c)
                self.pressure[c] = value

    @ti.kernel
    def _rbgs_sweep(self, colour: i32):
        self._rbgs_colour(colour)

    @ti.kernel
    def _rbgs_iterations(self):
        for _ in ti.static(range(RBGS_ITERATIONS_PER_LAUNCH)):
            self._rbgs_colour(0)
            self._rbgs_colour(1)

    @ti.kernel
    def _subtract_gradient(self):
        """u_d -= (phi_b - phi_a) / h on faces between two fluid cells or a fluid cell and an
        open ghost (phi = 0); faces at walls and solids keep their prescribed velocity."""
        for I in ti.grouped(self.velocity):
            for d in ti.static(range(3)):
                if self._face_valid(d, I):
                    a = I
                    a[d] -= 1
                    ba, oa = self._blocked(a)
                    bb, ob = self._blocked(I)
                    if ba == 0 and bb == 0:
                        # branches, not a select: an outside index must never be read
                        pa, pb = 0.0, 0.0
                        if oa == 0:
                            pa = self.pressure[a]
                        if ob == 0:
                            pb = self.pressure[I]
                        self.velocity[I][d] -= (pb - pa) * ti.static(1.0 / self.h)

    @ti.kernel
    def _residual_ratio(self):
        before = self.divergence_max_before[None]
        self.residual[None] = 0.0
        if before > 0.0:
            self.residual[None] = self.divergence_max_after[None] / before
