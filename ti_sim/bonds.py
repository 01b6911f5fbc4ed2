"""Pore springs (bonds): stiffness from the shared Voronoi face, and the per-bond response.

Calibration (rigid-body-spring network, Bolander & Saito): a bond of face area A, polar
moment J and rest length L gets k_n = E A / L, k_s = a k_n, bending k_b = E (J/2) / L and
twist k_t = a E J / L (a = material.shear_ratio). The spring acts at the face centroid.
"""
import math

import numpy as np
import taichi as ti

from .rigid import quat_conj, quat_mul, quat_rotate, quat_to_rotvec

# Break modes, as logged and reported; 0 means the bond is intact ("crush": an end element was
# crushed into debris).
MODES = ("tension", "shear", "bending", "twist", "crush")
INTACT = 0
TENSION, SHEAR, BENDING, TWIST, CRUSH = 1, 2, 3, 4, 5


def friction_slope(compressive_strength_ratio: float) -> float:
    """tan(phi) of the Mohr-Coulomb envelope whose uniaxial compressive strength is
    `compressive_strength_ratio` times its tensile strength: sigma_c / sigma_t = (1 + sin phi)
    / (1 - sin phi) (Jaeger, Cook & Zimmerman, Fundamentals of Rock Mechanics, 4th ed., 6.3),
    so tan phi = (r - 1) / (2 sqrt r); 1.42 (phi = 55 deg) for r = 10."""
    r = compressive_strength_ratio
    return (r - 1.0) / (2.0 * math.sqrt(r))


@ti.func
def failure_ratios(measures, limit, friction):
    """Squared ratios of each break measure to its limit (a ratio above 1 breaks the bond),
    for the modes tension, shear, bending, twist.

    Mohr-Coulomb with a tension cut-off, in strains (k_n = E A / L and k_s = a E A / L make the
    face's mean stresses E times them): a compressive strain eps_c raises the shear limit to
    gamma_0 + tan(phi) eps_c and the twist limit in the same proportion; bending opens one side
    of the face in tension, so eps_c raises its limit by (1 + eps_c / eps_t). Compression alone
    never breaks a bond: a squeezed contact fails only in shear, far past the tensile strength.
    measures = (signed normal strain, shear strain^2, bending angle^2, twist angle^2); limit =
    (eps_t, gamma_0, bending angle, twist angle), each already times the bond's multiplier p."""
    strain = measures[0]
    squeeze = ti.max(-strain, 0.0)
    tension = ti.max(strain, 0.0) / limit[0]
    shear_limit = limit[1] + friction * squeeze
    widen = shear_limit / limit[1]
    bend_limit = limit[2] * (1.0 + squeeze / limit[0])
    return ti.Vector([tension * tension, measures[1] / (shear_limit * shear_limit),
                      measures[2] / (bend_limit * bend_limit),
                      measures[3] / (limit[3] * limit[3] * widen * widen)])


def element_mass_properties(volumes, density):
    """Mass (kg) and scalar moment of inertia (kg m^2) of each element: the cell's mass on a
    sphere of the cell's volume, I = 2/5 m r^2 (isotropic, so no gyroscopic term)."""
    mass = density * np.asarray(volumes, np.float64)
    r_equiv = np.cbrt(3.0 * np.asarray(volumes, np.float64) / (4.0 * np.pi))
    return mass, 0.4 * mass * r_equiv ** 2


def bond_constants(packing, material, mass, inertia, strength_scale=None):
    """Per-bond constants for the solver as float32/int32 numpy arrays (SI units)."""
    pairs = packing.bonds.astype(np.int64)
    i, j = pairs[:, 0], pairs[:, 1]
    pos = packing.positions.astype(np.float64)
    rest_length = np.linalg.norm(pos[j] - pos[i], axis=1)
    area = packing.bond_area.astype(np.float64)
    polar = packing.bond_polar_moment.astype(np.float64)
    E, a = material.youngs_modulus, material.shear_ratio
    k_n = E * area / rest_length
    k_s = a * k_n
    k_b = E * 0.5 * polar / rest_length
    k_t = a * E * polar / rest_length
    m_eff = mass[i] * mass[j] / (mass[i] + mass[j])
    i_eff = inertia[i] * inertia[j] / (inertia[i] + inertia[j])
    zeta = material.bond_damping_ratio
    scale = np.ones(len(pairs)) if strength_scale is None else np.asarray(strength_scale, np.float64)
    centroid = packing.bond_centroid.astype(np.float64)
    f32 = lambda x: np.ascontiguousarray(x, dtype=np.float32)
    return {
        "pair": np.ascontiguousarray(pairs, dtype=np.int32),
        "rest_length": f32(rest_length),
        "attach_i": f32(centroid - pos[i]),
        "attach_j": f32(centroid - pos[j]),
        # stiffness: normal, shear, bending, twist (N/m, N/m, N m/rad, N m/rad)
        "stiffness": f32(np.stack([k_n, k_s, k_b, k_t], 1)),
        "damping": f32(2.0 * zeta * np.stack([np.sqrt(m_eff * k_n), np.sqrt(m_eff * k_s),
                                               np.sqrt(i_eff * k_b), np.sqrt(i_eff * k_t)], 1)),
        "limit": break_limits(material, scale),
    }


def break_limits(material, scale) -> np.ndarray:
    """(B, 4) float32 break limits: tensile strain, shear strain, bending angle, twist angle,
    each times the bond's multiplier p (`scale`, (B,))."""
    base = np.array([material.tensile_strain_limit, material.shear_strain_limit,
                     material.bending_angle_limit, material.twist_angle_limit])
    return np.ascontiguousarray(np.asarray(scale, np.float64)[:, None] * base, dtype=np.float32)


@ti.func
def _inverse_jacobian_coefficient(angle_sqr):
    """c(theta) in J_l^-1(theta) = I - [theta]x / 2 + c [theta]x^2 (SO(3) log-map derivative);
    its series below 0.2 rad is exact to float32 and spares a sin and a cos."""
    c = 1.0 / 12.0 + angle_sqr / 720.0 + angle_sqr * angle_sqr / 30240.0
    if angle_sqr > 0.04:
        angle = ti.sqrt(angle_sqr)
        c = 1.0 / angle_sqr - (1.0 + ti.cos(angle)) / (2.0 * angle * ti.sin(angle))
    return c


@ti.func
def bond_response(u_i, u_j, rest_offset, q_i, q_j, v_i, v_j, w_i, w_j, attach_i, attach_j,
                  rest_length, stiffness, damping):
    """Pore-spring force on i, torques on i and j, elastic energy and the four break measures
    (signed normal strain, then the squares of shear strain, bending angle and twist angle).

    The pore-spring law F^p_KI = -k^p dx_KI, generalised: dx is the gap g between the two attachment
    points (both at the face centroid at rest), split along the current bond axis n into
    stretch s and shear h; the relative rotation theta = log(R_j R_i^T) splits into twist
    about n and bending across it. Energy
        U = 1/2 (k_n s^2 + k_s |h|^2 + k_b |theta_b|^2 + k_t theta_t^2),
    and the elastic forces and torques are its exact gradient (n depends on the centres,
    theta on both rotations through the log-map Jacobian), so the network conserves energy,
    momentum and angular momentum exactly. Damping acts at the midpoint of the attachment
    points. Units: N, N m, J; strains and angles in rad."""
    arm_i = quat_rotate(q_i, attach_i)
    arm_j = quat_rotate(q_j, attach_j)
    # from displacements u and the rest offset x0_j - x0_i: exact zero gap at rest in float32
    gap = (u_j - u_i) + (arm_j - attach_j) - (arm_i - attach_i)
    centre_line = rest_offset + (u_j - u_i)
    length = centre_line.norm()
    axis = centre_line / length
    stretch = gap.dot(axis)
    shear = gap - stretch * axis
    k_n, k_s, k_b, k_t = stiffness[0], stiffness[1], stiffness[2], stiffness[3]

    rotation = quat_to_rotvec(quat_mul(q_j, quat_conj(q_i)))  # log(R_j R_i^T), world frame
    twist = rotation.dot(axis)
    bend = rotation - twist * axis
    moment = k_b * bend + k_t * twist * axis  # dU/dtheta

    spring = k_n * stretch * axis + k_s * shear  # dU/dgap
    # dU/dn through the axis: (k_n - k_s) s h + (k_t - k_b) theta_t theta_b, over the length
    axis_term = ((k_n - k_s) * stretch * shear + (k_t - k_b) * twist * bend) / length
    c = _inverse_jacobian_coefficient(rotation.norm_sqr())
    half_turn = 0.5 * rotation.cross(moment)
    second = c * rotation.cross(rotation.cross(moment))
    force = spring + axis_term
    torque_i = arm_i.cross(spring) + moment - half_turn + second
    torque_j = -arm_j.cross(spring) - (moment + half_turn + second)

    gap_rate = (v_j + w_j.cross(arm_j)) - (v_i + w_i.cross(arm_i))
    stretch_rate = gap_rate.dot(axis)
    drag = damping[0] * stretch_rate * axis + damping[1] * (gap_rate - stretch_rate * axis)
    spin = w_j - w_i
    twist_rate = spin.dot(axis)
    drag_moment = damping[2] * (spin - twist_rate * axis) + damping[3] * twist_rate * axis
    force += drag
    torque_i += (arm_i + 0.5 * gap).cross(drag) + drag_moment
    torque_j += -(arm_j - 0.5 * gap).cross(drag) - drag_moment

    energy = 0.5 * (k_n * stretch * stretch + k_s * shear.norm_sqr()
                    + k_b * bend.norm_sqr() + k_t * twist * twist)
    # the last three squared, so no square roots: compared with the squared limits
    measures = ti.Vector([stretch / rest_length, shear.norm_sqr() / (rest_length * rest_length),
                          bend.norm_sqr(), twist * twist])
    return force, torque_i, torque_j, energy, measures
