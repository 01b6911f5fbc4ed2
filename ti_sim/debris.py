"""Debris particles: a fixed-capacity pool of pieces spawned by crushed elements.

Pieces are points for collision (ground, elements, projectiles; not each other, which
keeps them cheap), one-way: elements do not feel them. Each keeps its parent element (its
shape when drawn), size, mass, orientation and spin. Pieces at rest on the ground sleep
and are woken when an element or projectile touches them.
"""
import taichi as ti

from .rigid import quat_from_rotvec, quat_mul, vec3

SLEEP_AFTER = 20
"""Debris steps below the sleep speed on the ground before a piece falls asleep."""
WAKE_CHECK_EVERY = 8
"""A sleeping piece looks for bodies touching it every this many debris steps."""
DEAD, AWAKE, ASLEEP = 0, 1, 2


@ti.data_oriented
class DebrisPool:
    def __init__(self, capacity: int):
        self.capacity = capacity
        self.x = ti.Vector.field(3, ti.f32, capacity)
        self.v = ti.Vector.field(3, ti.f32, capacity)
        self.q = ti.Vector.field(4, ti.f32, capacity)
        self.spin = ti.Vector.field(3, ti.f32, capacity)
        self.size = ti.field(ti.f32, capacity)      # m, the piece's linear size
        self.mass = ti.field(ti.f32, capacity)      # kg
        self.parent = ti.field(ti.i32, capacity)    # element whose Voronoi piece it is
        self.state = ti.field(ti.i32, capacity)
        self.still = ti.field(ti.i32, capacity)
        self.count = ti.field(ti.i32, ())           # slots handed out, past the end too (never freed)
        self.steps = ti.field(ti.i32, ())

    @ti.func
    def clear(self):
        self.count[None] = 0
        self.steps[None] = 0

    @ti.func
    def put(self, slot, position, velocity, orientation, spin, size, mass, parent):
        """A new piece in `slot` (handed out by the caller); False when the slot is past the
        pool's end (the caller sends its mass to dust). No overflow counter: an atomic here,
        in the caller's loop, made Vulkan (SPIR-V) drop the loop's results."""
        fits = slot < self.capacity
        if fits:
            self.x[slot] = position
            self.v[slot] = velocity
            self.q[slot] = orientation
            self.spin[slot] = spin
            self.size[slot] = size
            self.mass[slot] = mass
            self.parent[slot] = parent
            self.state[slot] = AWAKE
            self.still[slot] = 0
        return fits

    @ti.func
    def live_count(self):
        return ti.min(self.count[None], self.capacity)

    @ti.func
    def overflow(self):
        """Pieces that found the pool full (their mass went to dust): the slots handed out
        past its end."""
        return ti.max(self.count[None] - self.capacity, 0)

    @ti.func
    def bounce(self, k, normal, surface_velocity, restitution, friction):
        """Point collision response against a surface moving with surface_velocity."""
        relative = self.v[k] - surface_velocity
        v_n = relative.dot(normal)
        if v_n < 0.0:
            tangent = relative - v_n * normal
            t_norm = tangent.norm()
            # Coulomb: the tangential impulse is at most friction times the normal one
            keep = 1.0
            if t_norm > 1e-9:
                keep = ti.max(0.0, 1.0 - friction * (1.0 + restitution) * (-v_n) / t_norm)
            self.v[k] = surface_velocity + tangent * keep - restitution * v_n * normal
            self.spin[k] *= 0.8

    @ti.func
    def integrate(self, k, dt, gravity, air_velocity, drag):
        v = self.v[k] + dt * gravity
        v += (air_velocity - v) * (1.0 - ti.exp(-drag * dt))
        self.v[k] = v
        self.x[k] += dt * v
        self.q[k] = quat_mul(quat_from_rotvec(self.spin[k] * dt), self.q[k]).normalized()

    @ti.func
    def settle_check(self, k, sleep_speed):
        if self.x[k][1] <= 1e-3 and self.v[k].norm() < sleep_speed:
            self.still[k] += 1
            if self.still[k] > SLEEP_AFTER:
                self.state[k] = ASLEEP
                self.v[k] = vec3(0.0)
                self.spin[k] = vec3(0.0)
        else:
            self.still[k] = 0
