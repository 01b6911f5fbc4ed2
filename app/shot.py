"""One scene being simulated and drawn: the frame loop that the window and the video share.

A Shot owns a Simulation, the fragment mesh, the rasterizer and the camera; `frame()` advances
the simulation by one display frame (Simulation.step_frame) and draws it, `display_image()`
turns the drawing into the picture shown or written, and `record()` returns the per-frame
figures of `render --stats`. `ms` times each stage of the last frame; a stage that did not run
in it reads 0.
"""
import dataclasses
import time

import numpy as np
import taichi as ti

from ti_sim.config import Projectile
from ti_sim.build import build_simulation

from ti_render.camera import Camera
from ti_render.config import Lighting
from ti_render.fragments import FragmentMesh
from ti_render.raster import Rasterizer
from ti_render.spotlight import Spotlight
from ti_render.volume import VolumeConfig, VolumeRenderer

DUST_LOOK = VolumeConfig(extinction=0.5, downsample=2)
"""Scenes' dust: thinner than the volume renderer's test default, so the action shows, and
marched one ray per 2x2 pixels (bench render: the volume pass 1.8-2.4x faster, the error
against the 4x reference unchanged, and less added error than the default's own sampling)."""


def dust_look(lighting):
    """DUST_LOOK under the scene's light: sun and ambient on the dust scale with the
    scene's sun and ambient relative to the default lighting."""
    default = Lighting()
    return dataclasses.replace(
        DUST_LOOK, light_intensity=DUST_LOOK.light_intensity * lighting.sun_intensity / default.sun_intensity,
        ambient=DUST_LOOK.ambient * lighting.ambient / default.ambient)


STAGE_NAMES = ("sim", "dust", "raster", "volume", "composite", "timeline")
"""The stages of a frame, in order: the elements (and debris), the dust grid, the opaque
drawing with its shadow maps, the dust's volume pass, the composite into the displayed
8-bit picture (the window: its image, overlay, HUD and present), and the copy of the frame's
state into the window's timeline or the render's --cache (0 when there is none)."""
SUN_SHADOW_RES = 1024
"""Side of the sun's shadow map, texels (times Shot's shadow_scale)."""
DEBRIS_TRIANGLES = 60_000
"""Room for debris pieces in the draw buffers (about 1,500 pieces of ~40 triangles)."""


class Shot:
    def __init__(self, scene, res=(640, 360), seed=0, fps=30, ssaa=1, volume_method="hull",
                 volume_samples=None, camera="home", shadow_scale=1.0, volume_downsample=None):
        """ssaa: 2 renders at twice the resolution and averages; shadow_scale multiplies the
        side of the sun's and the spotlight's shadow maps; volume_samples: see VolumeRenderer;
        volume_downsample: VolumeConfig.downsample (None: the dust look's own)."""
        self.scene, self.res, self.seed, self.fps = scene, tuple(res), seed, fps
        self.sim = build_simulation(scene, seed=seed)
        self.packing, self.world, self.control = self.sim.packing, self.sim.world, self.sim.control
        self.fragments = FragmentMesh(self.packing, self.world.model, self.world.state, self.sim.debris,
                                      debris_triangles=DEBRIS_TRIANGLES if self.world.crushing else 0)
        self.raster = Rasterizer(self.res, max_vertices=self.fragments.capacity_vertices,
                                 max_triangles=self.fragments.capacity_triangles,
                                 max_spheres=self.world.n_projectiles, ssaa=ssaa,
                                 shadow_res=int(round(SUN_SHADOW_RES * shadow_scale)))
        self.raster.set_material_colors(surface=scene.surface_color, crack=scene.crack_color)
        self.lighting = lit = scene.lighting
        self.raster.set_lighting(lit)
        self.spotlight = None if lit.spot is None else Spotlight.of(
            dataclasses.replace(lit.spot, shadow_res=int(round(lit.spot.shadow_res * shadow_scale))),
            max_spheres=self.world.n_projectiles)
        lo, hi = self.packing.positions.min(0), self.packing.positions.max(0)
        centre = 0.5 * (lo + hi)
        centre[1] = 0.5 * hi[1]
        self.raster.set_shadow_bounds(centre, 0.75 * float(np.linalg.norm(hi - lo)) + 2.0)
        self.bounds = (lo, hi)
        self.camera = self.camera_preset(camera)
        self.volume = None
        if self.world.dust is not None:
            look = dust_look(lit)
            if volume_downsample is not None:
                look = dataclasses.replace(look, downsample=int(volume_downsample))
            self.volume = VolumeRenderer(self.res, self.world.dust, method=volume_method, config=look)
        self.volume_samples = volume_samples
        self._volumes = {}   # renderers built by set_volume, by method
        self.frame_index = 0
        self.last_substeps = 0
        self.last_sim_dt = 0.0
        self.ms_per_substep = None  # the last simulated frame's cost (the window's budget)
        self.ms = dict.fromkeys(STAGE_NAMES, 0.0)

    def camera_preset(self, name="home"):
        """The scene's own camera ('home'), or one framing the object from the front (-z),
        back (+z), side (+x) or top, at the home camera's distance."""
        s = self.scene
        home = Camera(eye=s.camera_eye, target=s.camera_target, fov_y_deg=s.camera_fov)
        if name == "home":
            return home
        lo, hi = self.bounds
        target = 0.5 * (lo + hi)
        d = home.distance
        offsets = {"front": (0.0, 0.25, -1.0), "back": (0.0, 0.25, 1.0), "side": (1.0, 0.25, 0.0),
                   "top": (0.0, 1.0, -0.02)}
        if name not in offsets:
            raise ValueError(f"camera preset must be one of home, {', '.join(offsets)}; got {name!r}")
        direction = np.asarray(offsets[name]) / np.linalg.norm(offsets[name])
        return Camera(eye=target + d * direction, target=target, fov_y_deg=s.camera_fov)

    def set_control(self, mode, p0, pH, exponent, impact_speed=None, levels=None):
        """New strength multipliers (a new hierarchy depth, a new speed for the scene's
        projectiles), applied from the next reset; nothing is recompiled."""
        if levels is not None and levels != self.control.config.levels:
            self.control.set_levels(levels)
        self.world.set_strength_scale(self.control.scale(mode=mode, p0=p0, pH=pH, exponent=exponent))
        if impact_speed is not None:
            thrown = []
            for p in self.scene.projectiles:
                v = np.asarray(p.velocity, np.float64)
                v = v * (impact_speed / max(np.linalg.norm(v), 1e-9))
                thrown.append(dataclasses.replace(p, velocity=tuple(map(float, v))))
            self.sim.set_projectiles(thrown)

    def reset(self):
        self.sim.reset()
        self.frame_index = 0

    def step(self, max_substeps=None):
        """Advance the simulation by one display frame (1 / fps seconds), or by at most
        max_substeps substeps of it (the window's budget: slow motion instead of a stall)."""
        done = self.sim.step_frame(1.0 / self.fps, max_substeps=max_substeps)
        self.ms["sim"], self.ms["dust"] = done.ms_sim, done.ms_dust
        self.last_substeps, self.last_sim_dt = done.substeps, done.sim_dt
        self.ms_per_substep = done.ms_sim / max(done.substeps, 1)
        self.frame_index += 1

    def hold(self):
        """A frame shown without simulating (paused): no substeps, no simulated time."""
        self.ms["sim"] = self.ms["dust"] = 0.0
        self.last_substeps, self.last_sim_dt = 0, 0.0

    def snapshot(self) -> dict:
        """This frame's whole simulated state (Simulation.snapshot), for a Timeline."""
        return self.sim.snapshot()

    def show(self, index: int, snapshot: dict):
        """Go to recorded frame `index` without simulating: the state is restored, so the
        next `step` goes on from there as the recorded run did."""
        self.sim.restore(snapshot)
        self.frame_index = index
        self.hold()

    def draw(self):
        """Render the current state into `raster.image` (and `raster.depth`)."""
        self.draw_opaque()
        self.ms["volume"] = 0.0
        if self.volume is not None and self.world.dust.has_dust():
            start = time.perf_counter()
            self.volume.render(self.camera, self.raster, samples=self.volume_samples,
                               light_dir=self.lighting.sun_direction, spotlight=self.spotlight)
            ti.sync()
            self.ms["volume"] = 1e3 * (time.perf_counter() - start)

    def draw_opaque(self):
        """Fragments, debris, balls and ground (with their shadows) into `raster`."""
        start = time.perf_counter()
        self.fragments.update()
        if self.world.crushing:
            eye = self.camera.basis()[0]
            focal_px = 0.5 * self.res[1] / self.camera.tan_half_fov()
            self.fragments.update_debris(ti.math.vec3(*eye), focal_px)
        w, frag = self.world, self.fragments
        if self.spotlight is not None:
            self.spotlight.render_shadow(frag.vertices, frag.triangles, frag.triangle_material,
                                         frag.capacity_triangles,
                                         spheres=(w.state.proj_x, w.state.proj_radius, w.n_projectiles))
        self.raster.render(self.camera, frag.vertices, frag.triangles, frag.triangle_material,
                           frag.capacity_triangles, w.state.proj_x, w.state.proj_radius, w.n_projectiles,
                           spotlight=self.spotlight)
        ti.sync()
        self.ms["raster"] = 1e3 * (time.perf_counter() - start)

    def frame(self):
        self.step()
        self.draw()

    def display_image(self) -> np.ndarray:
        """This frame's picture, (H, W, 3) uint8 sRGB (timed as the composite stage)."""
        start = time.perf_counter()
        rgb8 = self.raster.to_numpy_rgb8()
        self.ms["composite"] = 1e3 * (time.perf_counter() - start)
        return rgb8

    def throw_from_camera(self, u, v, speed=None, radius=None, density=None):
        """Throw a ball (the scene's click ball unless given) from the camera through screen
        point (u, v) in [0, 1]."""
        origin, direction = self.camera.ray_through(u, v, self.res[0] / self.res[1])
        ball = self.scene.click_projectile
        radius = radius or ball.radius
        start = origin + direction * (radius + 0.3)
        speed = speed or self.scene.click_speed
        self.world.throw(Projectile(position=tuple(map(float, start)),
                                    velocity=tuple(map(float, direction * speed)),
                                    radius=radius, density=density or ball.density))

    def set_volume(self, method):
        """Switch the dust renderer ('hull' or 'slices'); each compiles on its first use only
        (switching back reuses it)."""
        if self.world.dust is None or method == self.volume.method:
            return
        self._volumes[self.volume.method] = self.volume
        if method not in self._volumes:
            self._volumes[method] = VolumeRenderer(self.res, self.world.dust, method=method,
                                                   config=self.volume.config)
        self.volume = self._volumes[method]

    def dust_record(self):
        dust = self.world.dust
        if dust is None:
            return {"dust_residual": 0.0}
        ledger = dust.mass_balance()
        return {"dust_residual": dust.last_residual, "dust_grid_mass": ledger["total"],
                "dust_injected": ledger["injected"], "dust_dissipated": ledger["dissipated"],
                "dust_outflow": ledger["outflow"]}

    def record(self):
        """This frame's figures for --stats (one read of the world's totals), SI units:
        frame (index from 0), t (simulated s), substeps (this frame's), elements_alive,
        elements_asleep, elements_crushed, bonds_intact, bonds_broken ({mode: count} of the
        bonds broken so far), kinetic_energy, elastic_energy (J), grid_overflow (times an
        element went without contacts because its neighbour-grid cell or contact list was
        full), debris_alive, debris_overflow (debris the pool had no room for), mass_elements,
        mass_debris, mass_dust (kg in live elements, in debris, turned into dust),
        dust_residual (the air's max |divergence| after / before its last pressure
        projection), dust_grid_mass, dust_injected, dust_dissipated, dust_outflow (kg, the
        dust ledger: grid mass = injected - dissipated - outflow; absent without dust), and
        ms ({stage: milliseconds} of this frame's STAGE_NAMES, 0 for a stage that did not run)."""
        s = self.world.stats()
        return {"frame": self.frame_index - 1, "t": s.t, "substeps": self.last_substeps,
                "elements_alive": s.elements_alive, "elements_asleep": s.elements_asleep,
                "bonds_intact": s.bonds_intact,
                "bonds_broken": s.bonds_broken, "kinetic_energy": s.kinetic_energy,
                "elastic_energy": s.elastic_energy, "grid_overflow": s.grid_overflow,
                "elements_crushed": s.elements_crushed, "debris_alive": s.debris_alive,
                "debris_overflow": s.debris_overflow, "mass_elements": s.mass_elements,
                "mass_debris": s.mass_debris, "mass_dust": s.mass_dust,
                **self.dust_record(),
                "ms": {k: round(v, 3) for k, v in self.ms.items()}}
