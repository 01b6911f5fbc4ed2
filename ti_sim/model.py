"""The model: what a World knows of its object before it moves, uploaded once at build.

Element rest frames and inertia, the bond network (CSR adjacency, rest geometry, stiffness,
damping, break limits), the crush thresholds, the stable step bound, and the run-time
parameters (0-D fields, so the window's sliders change them without a recompile). Nothing
here is advanced by a substep; `set_strength_scale` and `set_parameters` are the only writers
after build.

Fields (N elements, B bonds; float32 unless said, SI units):

| field | shape | meaning |
|---|---|---|
| rest_position | (N, 3) | element centre at rest, m |
| radius | (N,) | element radius, m |
| mass, inertia | (N,) | kg; kg m^2 (a solid sphere of the cell's volume) |
| inv_mass, inv_inertia | (N,) | 0 for kinematic elements |
| kinematic | (N,) i32 | 1: motion prescribed (anchored while its velocity is 0) |
| bond_offset | (N+1,) i32 | element i's bonds are bond_slot[bond_offset[i]:bond_offset[i+1]] |
| bond_slot | (2B,) i32 | bond indices, per element in index order |
| bond_pair | (B, 2) i32 | the bond's elements (i, j) |
| rest_offset | (B, 3) | x0_j - x0_i, m |
| rest_length | (B,) | m |
| attach_i, attach_j | (B, 3) | the bond's contact point from each centre in the rest frame, m |
| stiffness, damping | (B, 4) | normal, shear, bending, twist: N/m, N/m, N m/rad, N m/rad; N s/m ... |
| limit | (B, 4) | break limits: tensile strain, shear strain, bending and twist angle (rad) |
| volume, element_size, crush_threshold | (N,) | crushing only: m^3, m, J |

`host` holds read-only numpy copies of these fields as uploaded (exports and host checks read
them there), `parameters` the run-time parameters' host values.
"""
import dataclasses
import os

import numpy as np
import taichi as ti

from . import bonds as bondlib
from . import contacts, crushing, step_bound
from .cache import CACHE_DIR, SOLVER_SOURCE, cached
from .config import ConfigError
from .fields import WORD, HostValues, write_fields


@ti.data_oriented
class Model:
    def __init__(self, packing, material, solver, kinematic=None, strength_scale=None, crush=None):
        self.solver, self.crush, self.packing = solver, crush, packing
        n = packing.positions.shape[0]
        mass, inertia = bondlib.element_mass_properties(packing.volumes, material.density)
        self._mass_properties = mass, inertia
        kin = np.zeros(n, bool) if kinematic is None else np.asarray(kinematic, bool)
        self._free = ~kin
        self.strength_scale = strength_scale
        self.contact_material = material
        consts = self._derive(material)
        self.n_elements, self.n_bonds = n, len(consts["pair"])
        self.total_mass = float(mass.sum())
        self.max_radius = float(packing.radii.max())
        self.min_radius = float(packing.radii.min())
        self.mean_radius = float(packing.radii.mean())
        self._allocate(n, max(self.n_bonds, 1))
        self._tabulated_restitution = None
        self.host = {}
        """numpy copies of the fields uploaded from the host (all but the run-time
        parameters), for host-side readers: exports, messages, set_state."""
        self._upload(packing, mass, inertia, kin, consts)
        self.set_parameters()

    def _allocate(self, n, nb):
        f32, i32 = ti.f32, ti.i32
        self.rest_position = ti.Vector.field(3, f32, n)
        self.radius = ti.field(f32, n)
        self.mass = ti.field(f32, n)
        self.inv_mass = ti.field(f32, n)
        self.inv_inertia = ti.field(f32, n)
        self.inertia = ti.field(f32, n)
        self.kinematic = ti.field(i32, n)
        self.bond_offset = ti.field(i32, n + 1)
        self.bond_slot = ti.field(i32, 2 * nb)
        self.bond_pair = ti.Vector.field(2, i32, nb)
        self.rest_offset = ti.Vector.field(3, f32, nb)
        self.rest_length = ti.field(f32, nb)
        self.attach_i = ti.Vector.field(3, f32, nb)
        self.attach_j = ti.Vector.field(3, f32, nb)
        self.stiffness = ti.Vector.field(4, f32, nb)
        self.damping = ti.Vector.field(4, f32, nb)
        self.limit = ti.Vector.field(4, f32, nb)
        if self.crush is not None:
            self.volume = ti.field(f32, n)
            self.element_size = ti.field(f32, n)
            self.crush_threshold = ti.field(f32, n)
        # run-time parameters (0-D, so sliders never recompile)
        self.gravity = ti.Vector.field(3, f32, ())
        self.youngs_modulus = ti.field(f32, ())
        self.restitution = ti.field(f32, ())
        self.contact_zeta_row = ti.field(f32, contacts.TABLE_H)  # zeta over omega dt for this e
        self.contact_omega_sqr = ti.field(f32, ())  # contacts are softened to omega <= this^0.5
        self.hertz_beta = ti.field(f32, ())  # the Hertz law's damping for this restitution
        self.friction = ti.field(f32, ())
        self.rolling_friction = ti.field(f32, ())
        self.global_damping = ti.field(f32, ())
        self.sleep_speed = ti.field(f32, ())
        self.friction_slope = ti.field(f32, ())  # tan(phi) of the bonds' Mohr-Coulomb envelope
        self.breakable = ti.field(ti.i32, ())  # 0 while settling: bonds hold at any strain
        damping = "hertz_beta" if self.material.contact_law == "hertz" else "contact_zeta_row"
        self.parameters = HostValues(self, (
            "gravity", "youngs_modulus", "restitution", damping, "contact_omega_sqr", "friction",
            "rolling_friction", "global_damping", "sleep_speed", "friction_slope", "breakable"))
        """The run-time parameters' host values (one upload for a change of any)."""

    def _upload(self, packing, mass, inertia, kin, consts):
        n = self.n_elements
        arrays = {"rest_position": packing.positions, "radius": packing.radii, "mass": mass, "inertia": inertia,
                  "inv_mass": np.where(kin, 0.0, 1.0 / mass), "inv_inertia": np.where(kin, 0.0, 1.0 / inertia),
                  "kinematic": kin, "bond_offset": np.zeros(n + 1), "bond_slot": np.zeros(0),
                  "bond_pair": np.zeros((0, 2))}
        if self.n_bonds:
            pair = consts["pair"]
            ends = np.concatenate([pair[:, 0], pair[:, 1]])
            ids = np.concatenate([np.arange(self.n_bonds)] * 2)
            order = np.lexsort((ids, ends))  # per element, bonds in index order: deterministic sums
            offset = np.zeros(n + 1, np.int32)
            np.cumsum(np.bincount(ends, minlength=n), out=offset[1:])
            arrays.update(bond_offset=offset, bond_slot=ids[order], bond_pair=pair,
                          rest_offset=(packing.positions[pair[:, 1]].astype(np.float64)
                                       - packing.positions[pair[:, 0]]))
            for name in ("rest_length", "attach_i", "attach_j", "stiffness", "damping", "limit"):
                arrays[name] = consts[name]
        if self.crush is not None:
            c = self.crush
            arrays.update(volume=packing.volumes, element_size=np.cbrt(packing.volumes),
                          crush_threshold=crushing.crush_energy(packing.volumes, c.distribution_modulus,
                                                                c.finest_size, c.surface_energy))
        self._write(arrays)

    def _write(self, arrays: dict):
        """Upload host arrays into the fields of the same names (one kernel launch; a bond
        array shorter than its field leaves zeros after it) and keep them in `host`."""
        arrays = {name: np.array(a, WORD[getattr(self, name).dtype]) for name, a in arrays.items()}
        for a in arrays.values():
            a.flags.writeable = False  # readers share them
        write_fields(self, arrays, names=arrays)
        self.host.update(arrays)

    def _derive(self, material):
        """The bond constants of `material` on this packing, and from them the stable step
        bound (dt_limit), the solver's substep (dt_max) and the figures behind them."""
        mass, inertia = self._mass_properties
        consts = bondlib.bond_constants(self.packing, material, mass, inertia, self.strength_scale)
        self._bond_constants = consts
        self._bond_step = self._bond_network_step(consts, material) if self.solver.step_bound == "spectral" else None
        self._bound_step(material)
        self.material = material
        return consts

    def _bond_network_step(self, consts, material):
        """step_bound.step_limit's `bond_step` for these bonds on the ground of `material`: the
        assembly and Lanczos solves take 0.9 s at 4k elements and 17 s at 64k, so they are kept
        on disk by their inputs."""
        mass, inertia, free = *self._mass_properties, self._free
        ground_k, ground_c = (g[free] for g in step_bound.ground_terms(self.packing, mass, material,
                                                                        self.solver.ground))
        names = ("pair", "stiffness", "damping", "attach_i", "attach_j")
        key = ("bond network step", SOLVER_SOURCE, self.packing.positions, mass, inertia,
               free, ground_k, ground_c, *(consts[name] for name in names))

        def solve():
            stiffness, damping = step_bound.bond_network_matrices(self.packing, consts, mass, inertia, free)
            return {"step": np.array(step_bound.bond_network_step(stiffness, damping, ground_k, ground_c))}

        step = cached(os.path.join(CACHE_DIR, "step_bound"), key, solve)["step"]
        return (*(float(x) for x in step), ground_k, ground_c)

    def _bound_step(self, contact_material):
        """omega_max, gamma_max, dt_limit and dt_max for the bonds as built and contacts of the
        material `contact_material` (its E and restitution)."""
        solver = self.solver
        limit, omega, gamma = self._limit(solver.step_bound, contact_material)
        if solver.dt is not None and solver.dt > limit:
            raise ConfigError(f"solver.dt = {solver.dt:.3g} s is above the stable limit "
                              f"{limit:.3g} s of this material and packing; use at most "
                              f"{limit:.3g} s or leave dt unset to sub-step automatically.")
        self.omega_max, self.gamma_max = omega, gamma
        self.dt_limit = limit
        """The stable step bound of this material and packing, s."""
        self.dt_max = solver.dt if solver.dt is not None else solver.dt_safety * self.dt_limit
        """The solver's substep, s: solver.dt, or dt_safety times the bound."""
        self.contact_material = contact_material

    def _limit(self, method, contact_material):
        """step_bound.step_limit by `method` for the bonds as built and these contacts."""
        mass, inertia = self._mass_properties
        bond_step = None
        if method == "spectral":
            bond_step = self._bond_step or self._bond_network_step(self._bond_constants, self.material)
        return step_bound.step_limit(method, self.packing, self._bond_constants, mass, inertia, contact_material,
                                     self.solver.ground, self._free, bond_step)

    def step_limit_with(self, method: str) -> float:
        """The stable step bound, s, that solver.step_bound = `method` would give this packing,
        bonds and contacts (bench accuracy runs both)."""
        return self._limit(method, self.contact_material)[0]

    def set_material(self, material):
        """Another material of the same density on the same packing, without a recompile:
        bond stiffness, damping and limits, the stable step, and the run-time parameters (all
        as a build with it would give them)."""
        if material.density != self.material.density:
            raise ConfigError("set_material keeps the element masses: the density must stay "
                              f"{self.material.density:g} kg/m^3 (got {material.density:g}).")
        if material.contact_law != self.material.contact_law:
            raise ConfigError("set_material keeps the compiled contact law: contact_law must stay "
                              f"{self.material.contact_law!r} (got {material.contact_law!r}); build a new World.")
        consts = self._derive(material)
        self._write({name: consts[name] for name in ("stiffness", "damping", "limit")})
        self.set_parameters()

    def set_parameters(self, gravity=None, youngs_modulus=None, restitution=None, friction=None,
                       global_damping=None, rolling_friction=None):
        """Run-time knobs; each left None returns to its config value. Contact stiffness
        follows E; bonds keep their own. A new E or restitution changes the contacts' terms of
        the stable step bound, so dt_limit and dt_max are computed again for them (a fixed
        solver.dt above the new bound raises ConfigError and changes nothing)."""
        m, s = self.material, self.solver
        e_young = youngs_modulus if youngs_modulus is not None else m.youngs_modulus
        e = restitution if restitution is not None else m.restitution
        if (e_young, e) != (self.contact_material.youngs_modulus, self.contact_material.restitution):
            self._bound_step(dataclasses.replace(m, youngs_modulus=e_young, restitution=e))
        if e != self._tabulated_restitution:
            hertz = self.material.contact_law == "hertz"
            self._contact_damping = ({"hertz_beta": contacts.hertz_beta(e)} if hertz
                                     else {"contact_zeta_row": contacts.damping_row(e)})
            self._tabulated_restitution = e
        self.damping_rate = global_damping if global_damping is not None else s.global_damping
        """1/s, the global damping (a host copy: the energy guard reads it every substep)."""
        self.parameters.set(contact_omega_sqr=(contacts.H_MAX / self.dt_max) ** 2,
                            gravity=gravity if gravity is not None else s.gravity, youngs_modulus=e_young,
                            restitution=e, friction=friction if friction is not None else m.friction,
                            rolling_friction=(rolling_friction if rolling_friction is not None
                                              else m.rolling_friction),
                            global_damping=self.damping_rate, sleep_speed=s.sleep_speed,
                            friction_slope=bondlib.friction_slope(m.compressive_strength_ratio), breakable=1,
                            **self._contact_damping)

    def relax(self, damping_rate: float):
        """Settling: bonds unbreakable, global damping at `damping_rate` 1/s, no sleeping
        (damped motion is slow long before it has converged); set_parameters() ends it."""
        self.damping_rate = damping_rate
        self.parameters.set(breakable=0, global_damping=damping_rate, sleep_speed=0.0)

    def set_strength_scale(self, scale):
        """New per-bond multipliers p of the break limits, (B,) or None for p = 1; no recompile."""
        self.strength_scale = scale
        scale = np.ones(self.n_bonds) if scale is None else scale
        self._write({"limit": bondlib.break_limits(self.material, scale)})
