"""The stable step bound: the largest substep at which the solver's update (symplectic Euler,
damping explicit) keeps every mode of the elements bounded.

One mode of angular frequency omega and damping rate gamma stays bounded while
dt^2 omega^2 + 2 gamma dt <= 4 (`stable_step`). For the bond network linearised at rest, with
stiffness K and damping C normalised by the masses (M^-1/2 K M^-1/2 over 6 degrees of freedom
per free element), the condition reads lambda_max(dt^2 K + 2 dt C) <= 4, and for symmetric
positive semidefinite K and C that is the update's exact stability limit, not a bound on it.
`solver.step_bound` says how it is applied:

- "gershgorin" (the default): lambda_max bounded by row sums, with no eigen solve; 1.4-1.7
  times below the real limit (bench stress).
- "spectral": solved at build with a few Lanczos solves (scipy's eigsh) of the bond network
  as built, with every element pressing the ground. Breaking a bond removes positive
  semidefinite terms from K and C, so the step stays stable as the object breaks; a stiffer
  or more damped ground set later (the window's contact sliders) is added by Weyl's
  inequality, without a new solve. Stable, but not the default: at the limit the fastest
  modes' energy error is several times that at the Gershgorin step (bench stress).

Either is then combined with the contact row: an element may instead press the ground and
CONTACTS_IN_BOUND other elements at once (contacts come and go, so they are taken apart from
the bond network: each bound is met on its own).
"""
import numpy as np
import scipy.sparse as sparse
from scipy.sparse.linalg import eigsh

CONTACTS_IN_BOUND = 6
"""Element contacts the stable-step bound lets one element press at once (besides the ground):
a heap or an overlapping packing loads each element from several sides."""

SPECTRAL_TOLERANCE = 1e-3
"""The spectral step is certified stable and within this fraction of the exact limit."""


def stable_step(omega, gamma):
    """Largest dt for which symplectic Euler with explicit damping keeps a mode of frequency
    omega and damping rate gamma bounded: dt^2 omega^2 + 2 gamma dt <= 4 (2 / omega undamped)."""
    return (np.sqrt(gamma * gamma + 4.0 * omega * omega) - gamma) / (omega * omega)


def _root(a, b):
    """Largest dt with dt^2 a + 2 dt b <= 4 (a, b >= 0): stable_step for omega^2 = a, gamma = b."""
    if a <= 0.0:
        return 2.0 / b if b > 0.0 else float("inf")
    return float(stable_step(np.sqrt(a), b))


def _ground_and_contacts(packing, mass, material, ground):
    """Per element: the ground's stiffness and damping over the mass (1/s^2, 1/s), and the
    contact row (ground and CONTACTS_IN_BOUND elements at the largest radius, with the
    contact damping of the restitution), omega^2 and gamma."""
    from .contacts import CONTACT_STIFFNESS_FACTOR
    r = packing.radii.astype(np.float64)
    r_max = float(r.max(initial=0.0))
    factor, zeta = CONTACT_STIFFNESS_FACTOR * material.youngs_modulus, material.contact_damping_ratio
    k_ground = factor * 2.0 * r_max if ground else 0.0
    ground_k, ground_c = k_ground / mass, 2.0 * zeta * np.sqrt(k_ground * mass) / mass
    k_contact = factor * 2.0 * r * r_max / np.maximum(r + r_max, 1e-30)
    contact = (k_ground + CONTACTS_IN_BOUND * k_contact * (1.0 + np.sqrt(mass / mass.min()))) / mass
    return ground_k, ground_c, contact, 2.0 * zeta * np.sqrt(contact)


def _row_sums(pair, mass, inertia, trans_coeff, rot_coeff, trans, rot):
    """Gershgorin row sums of M^-1/2 C M^-1/2 over the bonds, added into trans and rot."""
    i, j = pair[:, 0], pair[:, 1]
    geo_m = 1.0 / np.sqrt(mass[i] * mass[j])
    geo_i = 1.0 / np.sqrt(inertia[i] * inertia[j])
    np.add.at(trans, i, trans_coeff * (1.0 / mass[i] + geo_m))
    np.add.at(trans, j, trans_coeff * (1.0 / mass[j] + geo_m))
    np.add.at(rot, i, rot_coeff * (1.0 / inertia[i] + geo_i))
    np.add.at(rot, j, rot_coeff * (1.0 / inertia[j] + geo_i))


def gershgorin_limits(packing, bonds, mass, inertia, material, ground=True):
    """(omega_max, gamma_max): upper bounds of the highest angular frequency (rad/s) and of the
    largest damping rate (1/s) of the elements' modes.

    Gershgorin on M^-1/2 K M^-1/2: omega^2 <= max_i sum_j k_ij (1/m_i + 1/sqrt(m_i m_j)), for
    translation (k = max(k_n, k_s), plus one ground contact) and rotation (k_b or k_t plus the
    shear spring's lever k_s |a|^2); the same sums over the bonds' damping coefficients bound
    gamma. Each element takes the larger of its bonded and its contact row (ground: whether
    the ground plane is there to press)."""
    n = len(mass)
    pair = bonds["pair"].astype(np.int64)
    k = bonds["stiffness"].astype(np.float64)
    c = bonds["damping"].astype(np.float64)
    lever = np.maximum(np.sum(bonds["attach_i"].astype(np.float64) ** 2, 1),
                       np.sum(bonds["attach_j"].astype(np.float64) ** 2, 1))
    ground_k, ground_c, contact, contact_damp = _ground_and_contacts(packing, mass, material, ground)
    trans, rot = ground_k.copy(), np.zeros(n)
    trans_damp, rot_damp = ground_c.copy(), np.zeros(n)
    _row_sums(pair, mass, inertia, np.maximum(k[:, 0], k[:, 1]),
              np.maximum(k[:, 2], k[:, 3]) + k[:, 1] * lever, trans, rot)
    c_trans = np.maximum(c[:, 0], c[:, 1])
    _row_sums(pair, mass, inertia, c_trans, np.maximum(c[:, 2], c[:, 3]) + c_trans * lever,
              trans_damp, rot_damp)
    omega2 = np.maximum(np.maximum(trans, contact), rot)
    gamma = np.maximum(np.maximum(trans_damp, contact_damp), rot_damp)
    return float(np.sqrt(omega2.max(initial=0.0))), float(gamma.max(initial=0.0))


def _skew(a):
    """(B, 3, 3) cross-product matrices [a]x."""
    z = np.zeros(len(a))
    return np.stack([np.stack([z, -a[:, 2], a[:, 1]], 1), np.stack([a[:, 2], z, -a[:, 0]], 1),
                     np.stack([-a[:, 1], a[:, 0], z], 1)], 1)


def bond_network_matrices(packing, bonds, mass, inertia, free, chunk=50_000):
    """(K, C): the bond network's stiffness and damping linearised at rest, normalised by the
    masses (M^-1/2 K M^-1/2), as sparse matrices over the free elements' 6 degrees of freedom
    (translation, rotation). A bond's gap g = du_j - du_i + dtheta_j x a_j - dtheta_i x a_i is
    held by k_n along its axis and k_s across it, its relative rotation dtheta_j - dtheta_i by
    k_t along the axis and k_b across it (bonds.bond_response, whose energy this is to second
    order); its dashpots act on the same rates."""
    n = len(mass)
    pos = packing.positions.astype(np.float64)
    scale = 1.0 / np.sqrt(np.repeat(np.stack([mass, inertia], 1), 3, 1).ravel())
    keep = np.flatnonzero(np.repeat(np.asarray(free, bool), 6))
    out = []
    for coeffs in (bonds["stiffness"], bonds["damping"]):
        total = sparse.csr_matrix((6 * n, 6 * n))
        for start in range(0, len(bonds["pair"]), chunk):  # chunks keep the dense blocks small
            part = slice(start, start + chunk)
            pair = bonds["pair"][part].astype(np.int64)
            coef = coeffs[part].astype(np.float64)
            axis = pos[pair[:, 1]] - pos[pair[:, 0]]
            axis /= np.linalg.norm(axis, axis=1, keepdims=True)
            along = axis[:, :, None] * axis[:, None, :]
            across = np.eye(3) - along
            eye = np.broadcast_to(np.eye(3), along.shape)
            gap = np.concatenate([-eye, _skew(bonds["attach_i"][part].astype(np.float64)), eye,
                                  -_skew(bonds["attach_j"][part].astype(np.float64))], 2)
            turn = np.concatenate([0.0 * eye, -eye, 0.0 * eye, eye], 2)
            gap_k = coef[:, 0, None, None] * along + coef[:, 1, None, None] * across
            turn_k = coef[:, 3, None, None] * along + coef[:, 2, None, None] * across
            blocks = (np.einsum("bki,bkl,blj->bij", gap, gap_k, gap)
                      + np.einsum("bki,bkl,blj->bij", turn, turn_k, turn))
            dof = np.concatenate([6 * pair[:, :1] + np.arange(6), 6 * pair[:, 1:] + np.arange(6)], 1)
            rows = np.broadcast_to(dof[:, :, None], blocks.shape)
            cols = np.broadcast_to(dof[:, None, :], blocks.shape)
            total = total + sparse.csr_matrix((blocks.ravel(), (rows.ravel(), cols.ravel())),
                                              shape=(6 * n, 6 * n))
        normalised = sparse.diags(scale) @ total @ sparse.diags(scale)
        out.append(normalised.tocsr()[keep][:, keep])
    return out[0], out[1]


def _top(matrix, start):
    """The largest eigenvalue of a symmetric positive semidefinite matrix and its unit
    eigenvector (Lanczos from the given start, so the bound is the same on every run)."""
    if not np.any(matrix.data):
        return 0.0, start / np.linalg.norm(start)
    if matrix.shape[0] == 1:
        return float(matrix[0, 0]), np.ones(1)
    value, vector = eigsh(matrix, k=1, which="LA", v0=start, tol=1e-8)
    return float(value[0]), vector[:, 0]


def bond_network_step(stiffness, damping, ground_k, ground_c, iterations=12):
    """(dt, omega, gamma): the largest dt with lambda_max(dt^2 K + 2 dt C) <= 4 for the
    mass-normalised K and C (`bond_network_matrices`) with the ground's ground_k and ground_c
    (per free element, 1/s^2 and 1/s) on each translation, within SPECTRAL_TOLERANCE below
    it, and the frequency and damping rate of the mode that sets it.

    f(dt) = lambda_max(dt^2 K + 2 dt C) is the largest of quadratics in dt, one per unit
    vector, so f(dt) >= dt^2 a + 2 dt b with a = v.Kv, b = v.Cv for the top vector v at any
    dt: that quadratic's root is above f's, and iterating it from above converges down to
    f's root. Each iterate is certified: f(s dt) <= s f(dt) for s <= 1 (both terms PSD), so
    dt 4 / f(dt) is stable whatever f(dt) is."""
    if stiffness.shape[0] == 0:
        return float("inf"), 0.0, 0.0
    on_translations = lambda g: sparse.diags(np.stack([g, g, g, 0 * g, 0 * g, 0 * g], 1).ravel())
    stiffness = (stiffness + on_translations(ground_k)).tocsr()
    damping = (damping + on_translations(ground_c)).tocsr()
    start = np.random.default_rng(0).standard_normal(stiffness.shape[0])  # fixed, and in no null space
    lam_k, _ = _top(stiffness, start)
    lam_c, _ = _top(damping, start)
    dt = _root(lam_k, lam_c)  # Weyl: f(dt) <= dt^2 lam_k + 2 dt lam_c
    if not np.isfinite(dt):
        return dt, 0.0, 0.0
    best, mode = 0.0, (np.sqrt(lam_k), lam_c)
    for _ in range(iterations):
        value, vector = _top(dt * dt * stiffness + 2.0 * dt * damping, start)
        start = vector
        certified = dt * min(1.0, 4.0 / value)
        a, b = float(vector @ (stiffness @ vector)), float(vector @ (damping @ vector))
        if certified > best:
            best, mode = certified, (np.sqrt(a), b)
        above = _root(a, b)  # the limit lies at or below this
        if best >= (1.0 - SPECTRAL_TOLERANCE) * above:
            break
        dt = above
    return best, float(mode[0]), float(mode[1])


def step_limit(method, packing, bonds, mass, inertia, material, ground, free, bond_step=None):
    """(dt_limit, omega, gamma) for the bonds as built and the contacts of `material`:
    `method` "gershgorin" or "spectral" (then `bond_step` is (dt, omega, gamma, ground_k,
    ground_c): bond_network_step's result for these bonds, the free elements `free` and that
    ground). omega and gamma are those of the bound's binding mode (for "gershgorin", the
    bounds of both)."""
    if method == "gershgorin":
        omega, gamma = gershgorin_limits(packing, bonds, mass, inertia, material, ground)
        return float(stable_step(omega, gamma)), omega, gamma
    ground_k, ground_c, contact, contact_damp = _ground_and_contacts(packing, mass, material, ground)
    limits = [_contact_limit(contact, contact_damp)]
    dt_b, omega_b, gamma_b, solved_k, solved_c = bond_step
    if np.isfinite(dt_b):
        # a ground stiffer or more damped than solved for adds at most dt^2 g_k + 2 dt g_c
        # (Weyl); at s dt_b the rest gives at most 4 s, so s^2 dt_b^2 g_k + s (4 + 2 dt_b g_c)
        # - 4 <= 0 gives the step that holds both
        g_k = float(np.max(ground_k[free] - solved_k, initial=0.0))
        g_c = float(np.max(ground_c[free] - solved_c, initial=0.0))
        lin, quad = 4.0 + 2.0 * dt_b * g_c, dt_b * dt_b * g_k
        s = 4.0 / lin if quad == 0.0 else (np.sqrt(lin * lin + 16.0 * quad) - lin) / (2.0 * quad)
        limits.append((s * dt_b, omega_b, gamma_b))
    return min(limits)


def contact_row_step(packing, mass, material, ground):
    """(dt, omega, gamma) of the contact row alone: the lightest element pressing the ground and
    CONTACTS_IN_BOUND elements of the largest radius."""
    _, _, contact, contact_damp = _ground_and_contacts(packing, mass, material, ground)
    return _contact_limit(contact, contact_damp)


def _contact_limit(contact, contact_damp):
    omega, gamma = float(np.sqrt(contact.max(initial=0.0))), float(contact_damp.max(initial=0.0))
    return float(stable_step(omega, gamma)), omega, gamma


def ground_terms(packing, mass, material, ground):
    """(ground_k, ground_c) per element: the ground's stiffness and damping over the mass."""
    ground_k, ground_c, _, _ = _ground_and_contacts(packing, mass, material, ground)
    return ground_k, ground_c
