"""Rigid-body rotation helpers as Taichi functions: unit quaternions (w, x, y, z).

Orientation q maps body to world; the update is the exponential map of the world angular
velocity, which is exact for a constant angular velocity.
"""
import taichi as ti

vec3 = ti.types.vector(3, ti.f32)
vec4 = ti.types.vector(4, ti.f32)


@ti.func
def quat_mul(a, b):
    return vec4(a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
                a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
                a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
                a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0])


@ti.func
def quat_conj(q):
    return vec4(q[0], -q[1], -q[2], -q[3])


@ti.func
def quat_rotate(q, v):
    """R(q) v without building the matrix: v + 2 u x (u x v + w v), u = vector part."""
    u = vec3(q[1], q[2], q[3])
    t = 2.0 * u.cross(v)
    return v + q[0] * t + u.cross(t)


@ti.func
def quat_from_rotvec(theta):
    """exp map: rotation by |theta| about theta/|theta|."""
    angle = theta.norm()
    half = 0.5 * angle
    # sin(x)/x series below 1e-4 rad keeps float32 exact near zero
    s = 0.5 - angle * angle / 48.0
    if angle > 1e-4:
        s = ti.sin(half) / angle
    return vec4(ti.cos(half), theta[0] * s, theta[1] * s, theta[2] * s)


@ti.func
def quat_to_rotvec(q):
    """log map (shortest rotation): the rotation vector theta with exp(theta) = +-q."""
    w = q[0]
    u = vec3(q[1], q[2], q[3])
    if w < 0.0:
        w = -w
        u = -u
    s2 = u.norm_sqr()
    # 2 atan2(s, w) / s; below s = 0.05 (0.1 rad, every intact bond) its series is exact to
    # float32 and avoids atan2, the dearest call of the bond stage
    x = s2 / (w * w)
    scale = (2.0 / w) * (1.0 - x / 3.0 + x * x / 5.0)
    if s2 > 2.5e-3:
        s = ti.sqrt(s2)
        scale = 2.0 * ti.atan2(s, w) / s
    return u * scale
