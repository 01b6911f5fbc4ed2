"""Dust: a 3D Stable-Fluids grid (MAC-staggered air velocity, cell-centred dust density) with
MacCormack advection, buoyancy, vorticity confinement and a Jacobi / red-black Gauss-Seidel
pressure projection whose residual is measured every frame; bodies push the air as solid cells.

Layout. The domain is the box [lower, lower + dims * h] of cubic cells of edge h. `density`
(kg/m^3) lives at cell centres. `velocity` is one vec3 field of shape dims + 1 holding a MAC
grid: component d of entry (i, j, k) is the normal air velocity (m/s) on the lower-d face of
cell (i, j, k), i.e. at lower + h ((i, j, k) + 0.5 - 0.5 e_d); entries past the last face of a
component are unused and stay zero. Staggering makes the discrete divergence and gradient
adjoint, so the projection can drive the divergence to round-off (a collocated grid cannot).

Boundaries. The ground face (y = lower y) is a solid wall, and with `closed=True` every face
is. A wall or a solid cell fixes the normal velocity of its faces (zero for walls, the body's
velocity for solid cells) and is a Neumann boundary of the pressure solve; the tangential
velocity is left alone (free slip). Open faces are Dirichlet p = 0 for the pressure,
zero-gradient for velocity, and let clean air in: a back-trace that leaves the domain through
an open face reads density 0. Dust leaves through open faces; that outflow is booked as the
upwind flux rho * max(u_n, 0) * h^2 * dt of the boundary cells.

Mass. Semi-Lagrangian schemes are not conservative. With `conserve_mass=True` (default) each
frame's advected density is rescaled by one global factor so that the total equals the total
before advection minus the booked outflow; the raw scheme's error is kept in
`mass_advection_error`. Then total_mass() == injected - dissipated - outflow (round-off).
"""

import math

import numpy as np
import taichi as ti

from .config import DustConfig
from .dust_pressure import PressureProjection
from .fields import read_fields, write_fields
from .grid_sample import trilinear

f32, i32 = ti.f32, ti.i32
vec3 = ti.types.vector(3, f32)
ivec3 = ti.types.vector(3, i32)


@ti.data_oriented
class DustGrid(PressureProjection):
    """The dust fluid of one scene (see the module docstring for layout and boundaries).

    config: DustConfig; lower, upper: corners of the domain box, m (the grid covers it with
    cubic cells of h = longest extent / config.resolution and may overhang `upper` by less
    than a cell). closed: make all six faces solid walls (tests; default only the ground).
    conserve_mass: rescale after advection so the raw scheme's mass error is removed."""

    def __init__(self, config: DustConfig, lower, upper, closed: bool = False,
                 conserve_mass: bool = True):
        self.config = config
        lower = np.asarray(lower, np.float64).reshape(3)
        upper = np.asarray(upper, np.float64).reshape(3)
        extent = upper - lower
        if not np.all(extent > 0):
            raise ValueError(f"dust domain must have positive extent, got lower={lower}, upper={upper}")
        self.h = float(extent.max() / config.resolution)
        # at least 2 cells per axis so trilinear stencils always have two samples
        self.dims = tuple(max(2, int(math.ceil(e / self.h - 1e-6))) for e in extent)
        self.lower = tuple(float(x) for x in lower)
        self.upper = tuple(float(lower[a] + self.dims[a] * self.h) for a in range(3))
        self.cell_volume = self.h ** 3
        self.closed = bool(closed)
        self.closed_low = (self.closed, True, self.closed)   # the ground is always a wall
        self.closed_high = (self.closed, self.closed, self.closed)
        self.conserve_mass = bool(conserve_mass)
        self.last_residual = 0.0
        self._allocate()
        self.clear()

    def _allocate(self):
        n = self.dims
        faces = tuple(d + 1 for d in n)
        self.density = ti.field(f32, n)            # kg/m^3
        self.density_forward = ti.field(f32, n)    # MacCormack forward pass
        self.density_backward = ti.field(f32, n)   # backward pass, then the corrected value
        self.velocity = ti.Vector.field(3, f32, faces)           # m/s, MAC (module docstring)
        self.velocity_forward = ti.Vector.field(3, f32, faces)   # also the vorticity force
        self.velocity_backward = ti.Vector.field(3, f32, faces)  # also the corrected value
        self.velocity_centre = ti.Vector.field(3, f32, n)  # face average at cell centres, m/s
        self.departure = ti.Vector.field(3, f32, faces)    # MacCormack back-traced points, m
        self.vorticity_field = ti.Vector.field(3, f32, n)  # curl u at cell centres, 1/s
        self.pressure = ti.field(f32, n)       # phi = p dt / rho_air, m^2/s: u -= grad phi
        self.pressure_next = ti.field(f32, n)  # Jacobi's second buffer
        self.divergence = ti.field(f32, n)     # 1/s
        self.solid = ti.field(i32, n)          # number of bodies covering the cell centre
        self.stencil = ti.field(i32, n)        # the pressure row's open neighbours (dust_pressure.py)
        self.solid_velocity = ti.Vector.field(3, f32, n)  # m/s, mean velocity of those bodies
        self.source_mass = ti.field(f32, n)               # kg per cell, cleared by step
        self.source_momentum = ti.Vector.field(3, f32, n)  # kg m/s per cell, cleared by step
        # 0-D bookkeeping (read only on request, except residual once per step)
        self.deposit_count = ti.field(i32, ())
        self.divergence_max_before = ti.field(f32, ())
        self.divergence_max_after = ti.field(f32, ())
        self.residual = ti.field(f32, ())
        self.mass_injected = ti.field(f32, ())
        self.mass_removed_by_dissipation = ti.field(f32, ())
        self.mass_outflow = ti.field(f32, ())
        self.mass_advection_error = ti.field(f32, ())
        self.mass_scratch = ti.field(f32, 3)  # before advection, booked outflow, after advection
        self.mass_total = ti.field(f32, ())
        self.slab_sum = ti.field(f32, self.dims[0])  # _ordered_sum's partial sums
        self.cell_scratch = ti.field(f32, self.dims)  # a per-cell term to be summed in order

    # ------------------------------------------------------------------ geometry helpers
    @ti.func
    def _origin(self):
        return vec3(ti.static(self.lower[0]), ti.static(self.lower[1]), ti.static(self.lower[2]))

    @ti.func
    def _size(self):
        return ivec3(ti.static(self.dims[0]), ti.static(self.dims[1]), ti.static(self.dims[2]))

    @ti.func
    def _grid_coord(self, p):
        """Position p (m) in cell units from the lower corner (cell c spans [c, c + 1))."""
        return (p - self._origin()) * ti.static(1.0 / self.h)

    @ti.func
    def _cell_centre(self, c):
        return self._origin() + (ti.cast(c, f32) + 0.5) * ti.static(self.h)

    @ti.func
    def _face_centre(self, d: ti.template(), I):
        x = self._cell_centre(I)
        x[d] -= ti.static(0.5 * self.h)
        return x

    @ti.func
    def _inside_cells(self, c):
        s = self._size()
        return (c[0] >= 0 and c[1] >= 0 and c[2] >= 0 and c[0] < s[0] and c[1] < s[1]
                and c[2] < s[2])

    @ti.func
    def _face_valid(self, d: ti.template(), I):
        """Whether entry I of the MAC field holds a real face of component d."""
        ok = True
        for e in ti.static(range(3)):
            if ti.static(e == d):
                ok = ok and I[e] <= ti.static(self.dims[e])
            else:
                ok = ok and I[e] < ti.static(self.dims[e])
        return ok

    @ti.func
    def _sample_face(self, field: ti.template(), d: ti.template(), p):
        size = self._size()
        size[d] += 1
        c = self._grid_coord(p) - 0.5
        c[d] += 0.5
        return trilinear(field, d, c, size)

    @ti.func
    def _sample_velocity(self, field: ti.template(), p):
        """Air velocity (m/s) at p from a MAC field, each component trilinear from its faces."""
        u = vec3(0.0)
        for d in ti.static(range(3)):
            value, lo, hi = self._sample_face(field, d, p)
            u[d] = value
        return u

    @ti.func
    def _sample_density(self, field: ti.template(), p):
        """Density (kg/m^3) at p with its 8-sample min/max; 0 past an open face (clean air
        flows in), zero-gradient next to walls."""
        g = self._grid_coord(p)
        outside = False
        for a in ti.static(range(3)):
            if ti.static(not self.closed_low[a]):
                outside = outside or g[a] < 0.0
            if ti.static(not self.closed_high[a]):
                outside = outside or g[a] > ti.static(float(self.dims[a]))
        value, lo, hi = 0.0, 0.0, 0.0
        if not outside:
            value, lo, hi = trilinear(field, -1, g - 0.5, self._size())
        return value, lo, hi

    @ti.func
    def _centre_velocity_at(self, p):
        """Cell-centred air velocity at p, trilinear, zero-gradient outside (m/s)."""
        u, lo, hi = trilinear(self.velocity_centre, -1, self._grid_coord(p) - 0.5, self._size())
        return u

    @ti.func
    def _trace(self, x, dt):
        """Point reached from x after time dt along the frozen air velocity, m (RK2 midpoint;
        dt < 0 traces back). It reads the cell-centred copy of the velocity: one vec3
        stencil instead of three staggered ones keeps the advection kernels small."""
        mid = x + 0.5 * dt * self._centre_velocity_at(x)
        return x + dt * self._centre_velocity_at(mid)

    # ------------------------------------------------------------------ ordered sums
    @ti.func
    def _ordered_sum(self, field: ti.template(), out: ti.template(), slot: ti.template()):
        """out[slot] = the sum of `field` over the cells in a fixed order: x-slabs in parallel,
        each summed by one thread, then the slabs in order. Float sums of the ledger and of
        the mass-conserving rescale then repeat bit for bit whatever the thread count (two
        top-level loops: call it from a kernel's top level)."""
        for i in range(ti.static(self.dims[0])):
            acc = 0.0
            for j, k in ti.ndrange(ti.static(self.dims[1]), ti.static(self.dims[2])):
                acc += field[i, j, k]
            self.slab_sum[i] = acc
        ti.loop_config(serialize=True)
        for _ in range(1):
            total = 0.0
            for i in range(ti.static(self.dims[0])):
                total += self.slab_sum[i]
            out[slot] = total

    # ------------------------------------------------------------------ public funcs
    @ti.func
    def deposit(self, position, mass, velocity):
        """Inject `mass` kg of dust moving at `velocity` m/s into the cell containing
        `position` (clamped into the domain): source_mass += m, source_momentum += m v."""
        c = ti.math.clamp(ti.cast(ti.floor(self._grid_coord(position)), i32), 0, self._size() - 1)
        ti.atomic_add(self.source_mass[c], mass)
        ti.atomic_add(self.source_momentum[c], mass * velocity)
        ti.atomic_add(self.deposit_count[None], 1)

    @ti.func
    def velocity_at(self, p):
        """Trilinear air velocity at p, m/s; zero outside the domain (for debris drag)."""
        g = self._grid_coord(p)
        u = vec3(0.0)
        if (g >= 0.0).all() and (g <= ti.cast(self._size(), f32)).all():
            u = self._sample_velocity(self.velocity, p)
        return u

    @ti.func
    def density_at(self, p):
        """Trilinear dust density at p, kg/m^3 (0 outside the domain through open faces)."""
        value, lo, hi = self._sample_density(self.density, p)
        return value

    # ------------------------------------------------------------------ host API
    def has_dust(self) -> bool:
        """Whether the air holds haze or ever got a deposit (one read of a 0-D counter)."""
        return int(self.deposit_count[None]) > 0

    def total_mass(self) -> float:
        """sum(density) * cell volume, kg (one reduction, one read)."""
        self._sum_density(self.density)
        return float(self.mass_total[None]) * self.cell_volume

    def mass_balance(self) -> dict:
        """Ledger in kg: total == injected - dissipated - outflow (+ advection_error when
        conserve_mass is off)."""
        out = {"total": self.total_mass(), "injected": float(self.mass_injected[None]),
               "dissipated": float(self.mass_removed_by_dissipation[None]),
               "outflow": float(self.mass_outflow[None]),
               "advection_error": float(self.mass_advection_error[None])}
        return out

    @property
    def divergence_before(self) -> float:
        return float(self.divergence_max_before[None])

    @property
    def divergence_after(self) -> float:
        return float(self.divergence_max_after[None])

    def clear(self):
        """Back to the initial air: still, holding only the config's haze; sources and the
        ledger zeroed (the haze is booked as injected)."""
        haze = float(self.config.haze)
        self._clear(haze, haze * self.cell_volume * math.prod(self.dims), int(haze > 0.0))
        self.last_residual = 0.0

    @ti.kernel
    def _clear(self, haze: f32, haze_mass: f32, deposits: ti.i32):
        # one kernel: field fills and Python-scope writes compile a kernel each
        for f in ti.static((self.velocity, self.pressure, self.pressure_next, self.source_mass,
                            self.source_momentum, self.solid, self.solid_velocity)):
            for I in ti.grouped(f):
                f[I] = ti.zero(f[I])
        for I in ti.grouped(self.density):
            self.density[I] = haze
        for f in ti.static((self.mass_removed_by_dissipation, self.mass_outflow, self.mass_advection_error)):
            f[None] = 0.0
        self.mass_injected[None] = haze_mass
        self.deposit_count[None] = deposits

    def snapshot(self) -> dict:
        """Every field of the grid and its last residual, on the host."""
        return {"fields": read_fields(self), "last_residual": self.last_residual}

    def restore(self, snapshot: dict):
        """Back to a `snapshot()`, bit for bit."""
        write_fields(self, snapshot["fields"])
        self.last_residual = snapshot["last_residual"]

    def mark_solids(self, world):
        """Mark cells whose centre lies inside an element's or an active projectile's sphere
        as solid, with the mean velocity of the bodies covering it. The world's model and
        state are ti.template arguments: the same World never recompiles. Crushed elements
        (state.alive == 0) are skipped; bodies smaller than a cell that cover no cell centre
        do not block the air."""
        self._clear_solids()
        self._mark_solids(world.model, world.state)
        self._average_solid_velocity()

    def step(self, dt: float):
        """Advance the air one frame of dt s: sources, MacCormack advection, buoyancy,
        vorticity confinement, damping and dissipation, solid boundaries, projection.
        Sets self.last_residual (one read of a 0-D field)."""
        dt = float(dt)
        self._apply_sources()
        self._cell_velocity()  # the tracing velocity of both advections
        self._advect_density(dt)
        self._advect_velocity(dt)
        if self.config.vorticity > 0.0:
            self._cell_velocity()
            self._curl()
            self._vorticity_confinement(dt, self.config.vorticity)
        self._body_forces(dt, self.config.buoyancy, self.config.velocity_damping)
        self._dissipate(math.exp(-self.config.dissipation * dt))
        self.project()

    # ------------------------------------------------------------------ kernels: solids
    @ti.kernel
    def _clear_solids(self):
        for c in ti.grouped(self.solid):
            self.solid[c] = 0
            self.solid_velocity[c] = vec3(0.0)

    @ti.func
    def _cover_sphere(self, centre, radius, v):
        """Add body velocity v to every cell whose centre is within `radius` of `centre`."""
        g = self._grid_coord(centre)
        r = radius * ti.static(1.0 / self.h)
        lo = ti.max(ti.cast(ti.floor(g - r - 0.5), i32), 0)
        hi = ti.min(ti.cast(ti.ceil(g + r - 0.5), i32), self._size() - 1)
        for i in range(lo[0], hi[0] + 1):  # nested loops: ti.ndrange divides to unflatten
            for j in range(lo[1], hi[1] + 1):
                for k in range(lo[2], hi[2] + 1):
                    c = ivec3(i, j, k)
                    if (self._cell_centre(c) - centre).norm_sqr() <= radius * radius:
                        ti.atomic_add(self.solid[c], 1)
                        ti.atomic_add(self.solid_velocity[c], v)

    @ti.kernel
    def _mark_solids(self, model: ti.template(), state: ti.template()):
        ti.loop_config(serialize=True)  # overlapping bodies add their velocities in one order
        for i in range(model.n_elements):
            if state.alive[i] != 0:  # crushed elements no longer block the air
                self._cover_sphere(model.rest_position[i] + state.u[i], model.radius[i], state.v[i])
        for p in range(state.proj_in_use[None]):
            if state.proj_active[p] != 0:
                self._cover_sphere(state.proj_x[p], state.proj_radius[p], state.proj_v[p])

    @ti.kernel
    def _average_solid_velocity(self):
        # overlapping bodies: the cell moves with their mean velocity (deterministic, unlike
        # last-writer-wins)
        for c in ti.grouped(self.solid):
            if self.solid[c] > 1:
                self.solid_velocity[c] /= ti.cast(self.solid[c], f32)

    # ------------------------------------------------------------------ kernels: sources
    @ti.kernel
    def _apply_sources(self):
        """rho += m_src / V; face velocity u = (rho u + P_src / V) / (rho + m_src / V) with the
        two adjacent cells' densities and sources averaged onto the face (momentum-weighted
        blend, kg/m^3 and m/s)."""
        inv_v = ti.static(1.0 / self.cell_volume)
        for I in ti.grouped(self.velocity):
            for d in ti.static(range(3)):
                if self._face_valid(d, I):
                    a = I
                    a[d] -= 1
                    rho, src, mom, n = 0.0, 0.0, 0.0, 0.0
                    for c in ti.static((a, I)):  # the face's two cells
                        if self._inside_cells(c):
                            rho += self.density[c]
                            src += self.source_mass[c] * inv_v
                            mom += self.source_momentum[c][d] * inv_v
                            n += 1.0
                    if src > 0.0:
                        rho, src, mom = rho / n, src / n, mom / n
                        self.velocity[I][d] = (rho * self.velocity[I][d] + mom) / (rho + src)
        self._ordered_sum(self.source_mass, self.mass_scratch, 0)
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.mass_injected[None] += self.mass_scratch[0]
        for c in ti.grouped(self.density):
            m = self.source_mass[c]
            if m != 0.0:
                self.density[c] += m * inv_v
            self.source_mass[c] = 0.0
            self.source_momentum[c] = vec3(0.0)

    # ------------------------------------------------------------------ kernels: advection
    @ti.kernel
    def _sum_density(self, field: ti.template()):
        self._ordered_sum(field, self.mass_total, None)

    @ti.kernel
    def _advect_density(self, dt: f32):
        """MacCormack (Selle et al. 2008) for D rho / Dt = 0: forward semi-Lagrangian rho_f,
        backward rho_b from rho_f, rho_new = rho_f + (rho - rho_b) / 2 clamped to the min/max
        of the 8 samples around the back-traced point (no new extrema, so rho >= 0)."""
        volume = ti.static(self.cell_volume)
        self._ordered_sum(self.density, self.mass_scratch, 0)
        for c in ti.grouped(self.density):
            x = self._trace(self._cell_centre(c), -dt)
            self.departure[c] = x
            value, lo, hi = self._sample_density(self.density, x)
            self.density_forward[c] = value
        # booked outflow: upwind flux through open faces, in density-sum units (x volume = kg)
        for c in ti.grouped(self.density):
            flux = 0.0
            for a in ti.static(range(3)):
                if ti.static(not self.closed_low[a]):
                    if c[a] == 0:
                        flux += ti.max(-self.velocity[c][a], 0.0)
                if ti.static(not self.closed_high[a]):
                    if c[a] == ti.static(self.dims[a] - 1):
                        f = c
                        f[a] += 1
                        flux += ti.max(self.velocity[f][a], 0.0)
            out = 0.0
            if flux > 0.0 and self.solid[c] == 0:
                out = self.density[c] * flux * dt * ti.static(1.0 / self.h)
            self.cell_scratch[c] = out
        self._ordered_sum(self.cell_scratch, self.mass_scratch, 1)
        for c in ti.grouped(self.density):
            value, lo, hi = self._sample_density(self.density_forward,
                                                 self._trace(self._cell_centre(c), dt))
            self.density_backward[c] = value
        for c in ti.grouped(self.density):
            value, lo, hi = self._sample_density(self.density, self.departure[c])
            corrected = self.density_forward[c] + 0.5 * (self.density[c] - self.density_backward[c])
            corrected = ti.max(ti.math.clamp(corrected, lo, hi), 0.0)
            self.density_backward[c] = corrected
        self._ordered_sum(self.density_backward, self.mass_scratch, 2)
        ti.loop_config(serialize=True)
        for _ in range(1):
            before, outflow, after = self.mass_scratch[0], self.mass_scratch[1], self.mass_scratch[2]
            outflow = ti.min(outflow, before)
            self.mass_outflow[None] += outflow * volume
            self.mass_advection_error[None] += (after - (before - outflow)) * volume
            scale = 1.0
            if ti.static(self.conserve_mass):
                if after > 0.0:
                    scale = (before - outflow) / after
            self.mass_scratch[0] = scale
        for c in ti.grouped(self.density):
            self.density[c] = self.density_backward[c] * self.mass_scratch[0]

    @ti.kernel
    def _advect_face_forward(self, d: ti.template(), dt: f32):
        """MacCormack for the advection term of the momentum equation, D u_d / Dt = 0, on the
        faces of component d (one small kernel per pass and component: fast to compile).
        Forward pass: u_f at the back-traced departure point (stored)."""
        for I in ti.grouped(self.velocity):
            if self._face_valid(d, I):
                x = self._trace(self._face_centre(d, I), -dt)
                self.departure[I] = x
                value, lo, hi = self._sample_face(self.velocity, d, x)
                self.velocity_forward[I][d] = value

    @ti.kernel
    def _advect_face_backward(self, d: ti.template(), dt: f32):
        """Backward pass: u_b = u_f traced forward; then u_new = u_f + (u - u_b) / 2 clamped to
        the departure point's 8-sample min/max, into velocity_backward (u stays old)."""
        for I in ti.grouped(self.velocity):
            if self._face_valid(d, I):
                back, lo0, hi0 = self._sample_face(self.velocity_forward, d,
                                                   self._trace(self._face_centre(d, I), dt))
                value, lo, hi = self._sample_face(self.velocity, d, self.departure[I])
                corrected = self.velocity_forward[I][d] + 0.5 * (self.velocity[I][d] - back)
                self.velocity_backward[I][d] = ti.math.clamp(corrected, lo, hi)

    @ti.kernel
    def _copy_velocity(self):
        for I in ti.grouped(self.velocity):
            self.velocity[I] = self.velocity_backward[I]

    def _advect_velocity(self, dt):
        for d in range(3):
            self._advect_face_forward(d, dt)
            self._advect_face_backward(d, dt)
        self._copy_velocity()

    # ------------------------------------------------------------------ kernels: forces
    @ti.kernel
    def _cell_velocity(self):
        # face average to cell centres (tracing and vorticity)
        for c in ti.grouped(self.density):
            u = vec3(0.0)
            for d in ti.static(range(3)):
                f = c
                f[d] += 1
                u[d] = 0.5 * (self.velocity[c][d] + self.velocity[f][d])
            self.velocity_centre[c] = u

    @ti.kernel
    def _curl(self):
        """omega = curl u at cell centres by central differences (one-sided at the edges), 1/s."""
        s = self._size()
        for c in ti.grouped(self.density):
            grad = ti.Matrix.zero(f32, 3, 3)  # grad[a, b] = d u_b / d x_a
            for a in ti.static(range(3)):
                hi = c
                lo = c
                hi[a] = ti.min(c[a] + 1, s[a] - 1)
                lo[a] = ti.max(c[a] - 1, 0)
                span = ti.cast(hi[a] - lo[a], f32) * ti.static(self.h)
                du = self.velocity_centre[hi] - self.velocity_centre[lo]
                for b in ti.static(range(3)):
                    grad[a, b] = du[b] / span
            self.vorticity_field[c] = vec3(grad[1, 2] - grad[2, 1], grad[2, 0] - grad[0, 2],
                                           grad[0, 1] - grad[1, 0])

    @ti.kernel
    def _vorticity_confinement(self, dt: f32, epsilon: f32):
        """Fedkiw et al. 2001: f = epsilon h (N x omega), N = grad|omega| / |grad|omega||,
        an acceleration in m/s^2 (epsilon in 1/s per cell); the cell-centred force is averaged
        onto faces and applied for dt. The force is stored in velocity_forward."""
        s = self._size()
        for c in ti.grouped(self.density):
            g = vec3(0.0)
            for a in ti.static(range(3)):
                hi = c
                lo = c
                hi[a] = ti.min(c[a] + 1, s[a] - 1)
                lo[a] = ti.max(c[a] - 1, 0)
                span = ti.cast(hi[a] - lo[a], f32) * ti.static(self.h)
                g[a] = (self.vorticity_field[hi].norm() - self.vorticity_field[lo].norm()) / span
            n = g / (g.norm() + 1e-10)
            force = vec3(0.0)
            if self.solid[c] == 0:
                force = epsilon * ti.static(self.h) * n.cross(self.vorticity_field[c])
            self.velocity_forward[c] = force
        for I in ti.grouped(self.velocity):
            for d in ti.static(range(3)):
                if self._face_valid(d, I):
                    a = I
                    a[d] -= 1
                    f, n = 0.0, 0.0
                    if self._inside_cells(a):
                        f += self.velocity_forward[a][d]
                        n += 1.0
                    if self._inside_cells(I):
                        f += self.velocity_forward[I][d]
                        n += 1.0
                    self.velocity[I][d] += dt * f / n

    @ti.kernel
    def _body_forces(self, dt: f32, buoyancy: f32, damping: f32):
        """Buoyancy a_y = buoyancy * rho (m/s^2, rho the face's mean of its cells' densities in
        kg/m^3), then exponential damping u *= exp(-velocity_damping dt) (drag on still air)."""
        keep = ti.exp(-damping * dt)
        for I in ti.grouped(self.velocity):
            if self._face_valid(1, I):
                a = I
                a[1] -= 1
                rho, n = 0.0, 0.0
                if self._inside_cells(a):
                    rho += self.density[a]
                    n += 1.0
                if self._inside_cells(I):
                    rho += self.density[I]
                    n += 1.0
                self.velocity[I][1] += dt * buoyancy * rho / n
            self.velocity[I] *= keep

    @ti.kernel
    def _dissipate(self, keep: f32):
        """Settling: rho *= exp(-dissipation dt) (= keep); the removed mass is booked, kg."""
        self._ordered_sum(self.density, self.mass_scratch, 0)
        ti.loop_config(serialize=True)
        for _ in range(1):
            self.mass_removed_by_dissipation[None] += self.mass_scratch[0] * (1.0 - keep) * ti.static(self.cell_volume)
        for c in ti.grouped(self.density):
            self.density[c] *= keep
