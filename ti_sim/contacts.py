"""The contact law: force between an element and another sphere, a projectile or the ground.

F^c_JI = -k_cn dx_cn - eta_cn v_cn - eta_ct v_ct, with a Coulomb cap |F_t| <= mu
|F_n|. The normal force is not clamped at zero, so a two-sphere collision reproduces the
configured restitution exactly (e = exp(-pi zeta / sqrt(1 - zeta^2))).
"""
import math

import taichi as ti

CONTACT_STIFFNESS_FACTOR = 0.5 * math.pi
"""k_cn = factor * E * r_eff: a bar of the sphere's cross-section pi r^2 over its diameter,
with r_eff = 2 r_i r_j / (r_i + r_j) (2 r_i against a rigid plane)."""

GROUND_RADIUS = 1.0e6
"""Radius standing in for the rigid ground in r_eff = 2 r_i r_j / (r_i + r_j) (-> 2 r_i)."""


@ti.func
def contact_stiffness(youngs_modulus, r_eff):
    """Normal contact stiffness k_cn in N/m for an effective radius r_eff in m."""
    return CONTACT_STIFFNESS_FACTOR * youngs_modulus * r_eff


@ti.func
def contact_force(normal, overlap, arm_i, arm_j, v_i, v_j, w_i, w_j, k_cn, eta, friction):
    """Force and torque on i from a contact with outward normal `normal` (from i toward the
    other body), overlap > 0 (m), contact-point arms from each centre; returns (F, T, energy).
    eta is the normal (and tangential) damping coefficient, N s/m."""
    relative = (v_j + w_j.cross(arm_j)) - (v_i + w_i.cross(arm_i))
    v_normal = relative.dot(normal)
    v_tangent = relative - v_normal * normal
    f_normal = -k_cn * overlap + eta * v_normal  # along `normal`; negative pushes i away
    f_tangent = eta * v_tangent
    cap = friction * ti.abs(f_normal)
    t_norm = f_tangent.norm()
    if t_norm > cap:
        f_tangent *= cap / t_norm
    force = f_normal * normal + f_tangent
    return force, arm_i.cross(f_tangent), 0.5 * k_cn * overlap * overlap


@ti.func
def damping_coefficient(k_cn, inv_mass_i, inv_mass_j, zeta):
    """eta = 2 zeta sqrt(m_eff k) with m_eff = 1 / (1/m_i + 1/m_j) (inverse 0 = immovable)."""
    return 2.0 * zeta * ti.sqrt(k_cn / (inv_mass_i + inv_mass_j))


@ti.func
def effective_radius(r_i, r_j):
    return 2.0 * r_i * r_j / (r_i + r_j)


@ti.data_oriented
class ContactLaw:
    """The law with the model's run-time parameters (E, the damping ratio of the restitution,
    friction), for every pair of spheres the integrator meets."""

    def __init__(self, model):
        self.model = model

    @ti.func
    def spheres(self, normal, overlap, r_i, r_j, inv_mass_i, inv_mass_j, v_i, v_j, w_i, w_j):
        """(force on i, torque on i, stored energy) of sphere i touching sphere j, `normal`
        from i toward j; inv_mass_j = 0 for an immovable body (the ground)."""
        m = self.model
        k = contact_stiffness(m.youngs_modulus[None], effective_radius(r_i, r_j))
        eta = damping_coefficient(k, inv_mass_i, inv_mass_j, m.contact_zeta[None])
        arm_i = normal * (r_i - 0.5 * overlap)
        arm_j = -normal * (r_j - 0.5 * overlap)
        return contact_force(normal, overlap, arm_i, arm_j, v_i, v_j, w_i, w_j, k, eta, m.friction[None])

    @ti.func
    def ground(self, x, v, w, radius, inv_mass):
        """The same against the ground plane y = 0 (nothing when the scene has none)."""
        force, torque, energy = ti.math.vec3(0.0), ti.math.vec3(0.0), 0.0
        overlap = radius - x[1]
        if ti.static(self.model.solver.ground):
            if overlap > 0.0:
                force, torque, energy = self.spheres(ti.math.vec3(0.0, -1.0, 0.0), overlap, radius, GROUND_RADIUS,
                                                     inv_mass, 0.0, v, ti.math.vec3(0.0), w, ti.math.vec3(0.0))
        return force, torque, energy
