"""Overlays over the window's image, drawn by GGUI's 3D scene with the Shot's camera:
element brittleness (blue = brittle, red = hard), bond level in the strength hierarchy (dark =
coarse, weak; bright = fine, strong), broken bonds by mode, the elements as spheres and the
dust bricks the volume renderer marches (points at elements, bond midpoints, brick centres)."""
import numpy as np
import taichi as ti

from ti_sim import bonds as bondlib

KINDS = ("off", "brittleness", "bond level", "broken bonds", "elements", "dust bricks")
NEEDS_MAP = ("brittleness", "bond level")
MODE_COLOURS = {bondlib.MODES[k]: c for k, c in enumerate(
    [(0.95, 0.3, 0.2), (0.95, 0.8, 0.2), (0.3, 0.8, 0.95), (0.75, 0.4, 0.95), (0.6, 0.6, 0.6)])}
"""Colour of each break mode (tension, shear, bending, twist, crush)."""
HIDDEN = -1.0e4
"""Where points that are not shown go (GGUI draws every point of a field)."""


def ramp(t):
    """Dark blue -> teal -> yellow for t in [0, 1] (bond level)."""
    t = np.clip(np.asarray(t, np.float64), 0.0, 1.0)[:, None]
    lo, mid, hi = np.array([0.15, 0.1, 0.45]), np.array([0.1, 0.65, 0.6]), np.array([1.0, 0.9, 0.2])
    return np.where(t < 0.5, lo + (mid - lo) * 2 * t, mid + (hi - mid) * (2 * t - 1))


@ti.data_oriented
class Overlay:
    def __init__(self, shot, kind=0):
        world, control = shot.world, shot.control
        self.world, self.volume, self.kind = world, shot.volume, kind
        n, nb = world.n_elements, max(world.n_bonds, 1)
        self.element_tint = ti.Vector.field(3, ti.f32, n)
        self.element_tint.fill(0.8)
        if self.volume is not None:
            self.brick_points = ti.Vector.field(3, ti.f32, int(np.prod(self.volume.brick_occupied.shape)))
        self.element_points = ti.Vector.field(3, ti.f32, n)
        self.element_colours = ti.Vector.field(3, ti.f32, n)
        self.bond_points = ti.Vector.field(3, ti.f32, nb)
        self.bond_colours = ti.Vector.field(3, ti.f32, nb)
        self.level_colours = ti.Vector.field(3, ti.f32, nb)
        self.mode_colours = ti.Vector.field(3, ti.f32, len(bondlib.MODES) + 1)
        self.has_map = control.brittleness is not None
        if self.has_map:
            b = control.brittleness.astype(np.float64)[:, None]
            red, blue = np.array([0.9, 0.15, 0.1]), np.array([0.15, 0.3, 0.95])
            self.element_colours.from_numpy((red + (blue - red) * b).astype(np.float32))
            self.set_levels(control)
        colours = np.zeros((len(bondlib.MODES) + 1, 3), np.float32)
        for k, name in enumerate(bondlib.MODES):
            colours[k + 1] = MODE_COLOURS[name]
        self.mode_colours.from_numpy(colours)
        self.radius = 0.35 * float(world.min_radius)
        self.element_radius = float(world.max_radius + world.min_radius) / 2

    def set_levels(self, control):
        """Bond-level colours after the hierarchy changed (an upload; nothing recompiles)."""
        if self.has_map:
            level = control.bond_levels / control.config.levels
            self.level_colours.from_numpy(ramp(level).astype(np.float32))

    @property
    def name(self):
        return KINDS[self.kind]

    def available(self, name):
        return (self.has_map or name not in NEEDS_MAP) and (self.volume is not None or name != "dust bricks")

    def cycle(self):
        self.kind = (self.kind + 1) % len(KINDS)
        while not self.available(KINDS[self.kind]):
            self.kind = (self.kind + 1) % len(KINDS)

    @ti.kernel
    def _bricks(self, volume: ti.template()):
        nb = ti.static(volume.brick_occupied.shape)
        for I in ti.grouped(volume.brick_max):
            p = ti.Vector([HIDDEN, HIDDEN, HIDDEN])
            if volume.brick_max[I] > ti.static(volume.config.threshold):
                p = volume._lower() + (ti.cast(I, ti.f32) + 0.5) * ti.static(volume.brick * volume.h)
            self.brick_points[(I[0] * nb[1] + I[1]) * nb[2] + I[2]] = p

    @ti.kernel
    def _update(self, model: ti.template(), state: ti.template(), kind: ti.i32):
        for i in self.element_points:
            self.element_points[i] = model.rest_position[i] + state.u[i]
        for b in self.bond_points:
            pair = model.bond_pair[b]
            mid = 0.5 * (model.rest_position[pair[0]] + state.u[pair[0]]
                         + model.rest_position[pair[1]] + state.u[pair[1]])
            state = state.bond_state[b]
            if kind == 2:
                self.bond_colours[b] = self.level_colours[b]
            else:
                self.bond_colours[b] = self.mode_colours[state]
                if state == 0:
                    mid = ti.Vector([HIDDEN, HIDDEN, HIDDEN])
            self.bond_points[b] = mid

    def draw(self, window, canvas, camera, aspect):
        """Draw the current overlay over the canvas (nothing when off)."""
        if self.kind == 0:
            return
        self._update(self.world.model, self.world.state, self.kind)
        eye, forward, _, up = camera.basis()
        gcam = ti.ui.Camera()
        gcam.position(*map(float, eye))
        gcam.lookat(*map(float, eye + forward))
        gcam.up(*map(float, up))
        gcam.fov(float(camera.fov_y_deg))
        scene = window.get_scene()
        scene.set_camera(gcam)
        scene.ambient_light((1.0, 1.0, 1.0))
        if self.name == "brittleness":
            scene.particles(self.element_points, self.radius * 2.0, per_vertex_color=self.element_colours)
        elif self.name == "elements":
            scene.point_light(pos=tuple(map(float, eye)), color=(0.8, 0.8, 0.8))
            scene.particles(self.element_points, self.element_radius, per_vertex_color=self.element_tint)
        elif self.name == "dust bricks":
            self._bricks(self.volume)
            scene.particles(self.brick_points, 0.08 * self.volume.brick * self.volume.h,
                            color=(0.9, 0.8, 0.3))
        else:
            scene.particles(self.bond_points, self.radius, per_vertex_color=self.bond_colours)
        canvas.scene(scene)
