"""The interactive GGUI window: shows the Shot's image and turns input into actions.

Left click throws a ball toward the cursor; right-drag orbits, middle-drag pans, +/- (or
Page Up/Down) zoom; Space pauses, N steps one frame, R resets, 1..9 switch scenes, O cycles
the overlays (brittleness, bond level, broken bonds by mode), P saves a screenshot, V starts
and stops recording an mp4 (both under out/), H shows the keys, Esc quits. GGUI reports no mouse-wheel
events, so zoom is on the keyboard. Scenes with a brittleness map get a control panel: the
mode, p0, pH, n, H and the impact speed, applied on reset without recompiling.

The timeline panel keeps the last frames (ti_sim/timeline.py, as many as the memory budget
holds): its slider and the Left and Right arrows scrub back and forth (GGUI reports no [ or ]
key events), "play" replays them at 1/4x to 2x, and Space resumes the simulation from the
frame shown, dropping the frames that followed it.
`run --replay` opens a cache written by `render --cache` in the same panel.
"""
import os
import sys
import time

import imageio.v2 as imageio
import numpy as np
import taichi as ti

from scenes import SCENES
from ti_sim.config import ConfigError, SimulationError

from app.shot import Shot
from ti_render.output import FrameWriter
from ti_render.overlay import Overlay
from ti_sim.timeline import DEFAULT_BUDGET_MB, Timeline

ORBIT_SPEED = 4.0  # radians per window width dragged
ZOOM_STEP = 1.15
TARGET_FPS = 30.0
"""Displayed frames per second the window paces itself for."""
SIM_MIN_MS = 15.0
"""Simulation time a displayed frame always gets, even when drawing alone misses TARGET_FPS:
the window then shows slow motion (and says so) rather than freezing the action."""
OUT_DIR = "out"
LIVE_RANGES = {"ball_speed": (1.0, 60.0), "ball_radius": (0.03, 0.6), "ball_density": (500.0, 12000.0),
               "restitution": (0.05, 1.0), "friction": (0.0, 1.5), "rolling_friction": (0.0, 1.0)}
"""The live sliders' ranges: m/s, m, kg/m^3, and the contacts' restitution, friction and rolling
resistance."""
REBUILD_RANGES = {"youngs_modulus": (1e6, 5e8), "strength": (0.2, 5.0)}
"""The sliders that rebuild the scene: Young's modulus, Pa, and a multiplier of the break limits."""
"""Where P (screenshots) and V (recordings) write, relative to the working folder."""
KEYS = (("left click", "throw a ball toward the cursor"), ("right drag", "orbit"),
        ("middle drag", "pan"), ("+ / -", "zoom"), ("Space", "pause / resume"),
        ("N", "one frame while paused"), ("Left / Right", "one recorded frame back / on"), ("R", "reset"),
        ("C", "next camera preset"),
        ("1..9", "switch scene"),
        ("O", "next overlay"), ("P", "screenshot to out/"), ("V", "start / stop recording to out/"),
        ("H", "this help"), ("Esc", "quit"))


REPLAY_SPEED_RANGE = (0.25, 2.0)
"""Playback of recorded frames: from a quarter to twice the shot's frame rate."""


class WindowApp:
    def __init__(self, scene, res=(640, 360), seed=0, headless=False, look=None, replay=None, fps=30,
                 timeline_mb=None):
        """replay: a ti_sim.timeline.CacheReader to play back instead of simulating; fps: the
        shot's frame rate; timeline_mb: the timeline's memory budget (default DEFAULT_BUDGET_MB)."""
        self.res, self.seed, self.frame_rate = res, seed, fps
        self.timeline_mb = timeline_mb or DEFAULT_BUDGET_MB
        self.replay = replay
        self.replay_speed = 1.0
        self.window = ti.ui.Window(f"destruction - {scene.name}", res, vsync=False,
                                   show_window=not headless)
        self.canvas = self.window.get_canvas()
        self.gui = self.window.get_gui()
        self.look = look or {}
        self.open_shot(scene)
        self.headless = headless  # GGUI has no input events without a shown window
        self.paused = False
        self.step_once = False
        self.show_help = False
        self.recorder = None
        self.drag_from = None
        self.fps = 0.0
        self.draw_ms = 0.0    # last frame's wall time outside the simulation
        self.events = []      # (frame, event) for run --stats
        # panels as (x, y, width, height) in window fractions, y from the top
        self.panels = [(0.01, 0.01, 0.6, 0.3), (0.01, 0.70, 0.6, 0.29), (0.74, 0.01, 0.25, 0.42),
                       (0.74, 0.44, 0.25, 0.55)]

    def open_shot(self, scene):
        self.shot = Shot(scene, res=self.res, seed=self.seed, fps=self.frame_rate, **self.look)
        self.start_timeline()
        self.failure = None  # the SimulationError that stopped the run, until reset
        self.notice = None   # the last live change that was refused, as one sentence
        self.overlay = Overlay(self.shot)
        m, ball = scene.material, scene.click_projectile
        self.settings = {"ball_speed": scene.click_speed, "ball_radius": ball.radius,
                         "ball_density": ball.density, "restitution": m.restitution,
                         "friction": m.friction, "rolling_friction": m.rolling_friction,
                         "youngs_modulus": m.youngs_modulus,
                         "strength": 1.0, "dust": scene.dust.enabled, "debris": scene.crush.enabled,
                         "volume": self.look.get("volume_method", "hull"),
                         "samples": self.look.get("volume_samples") or 0,
                         "spotlight": self.shot.spotlight is not None,
                         "sim_ms": getattr(self, "settings", {}).get("sim_ms", 0)}
        self.spotlight = self.shot.spotlight
        c = scene.control
        speeds = [float(np.linalg.norm(p.velocity)) for p in scene.projectiles]
        self.controls = {"mode": c.mode, "p0": c.p0, "pH": c.pH, "exponent": c.exponent,
                         "levels": c.levels, "speed": speeds[0] if speeds else 0.0}

    def switch_scene(self, index):
        names = list(SCENES)
        if index < len(names) and names[index] != self.shot.scene.name:
            self.replay = None
            self.open_shot(SCENES[names[index]])

    # ------------------------------------------------------------------ the timeline
    def start_timeline(self):
        """A replay shows the cache's first frame and plays it; a live shot records anew from
        its current (reset) state. `cursor` is the recorded frame shown, None at the live head."""
        self.playing, self.play_position, self.play_clock = False, 0.0, None
        if self.replay is not None:
            self.timeline, self.cursor = self.replay, None
            self.go_to(self.replay.first)
            self.playing = True
        else:
            self.timeline, self.cursor = Timeline(self.timeline_mb), None
            self.record_frame()

    def record_frame(self):
        """Keep the frame just simulated (timed as the frame's timeline stage)."""
        start = time.perf_counter()
        self.timeline.record(self.shot.frame_index, self.shot.snapshot())
        self.shot.ms["timeline"] = 1e3 * (time.perf_counter() - start)

    def go_to(self, index):
        """Show recorded frame `index` (clamped to what the timeline holds), paused there."""
        t = self.timeline
        index = int(min(max(index, t.first), t.last))
        if index != self.shot.frame_index or self.cursor is None:
            self.shot.show(index, t.get(index))
        self.cursor, self.play_position, self.play_clock = index, float(index), None
        self.paused = True

    def scrub(self, frames):
        """Left and Right: one recorded frame back (-1) or on (+1) from the frame shown."""
        self.playing = False
        self.go_to((self.shot.frame_index if self.cursor is None else self.cursor) + frames)
        self.log(f"scrub {self.cursor}")

    def resume(self):
        """Go on simulating from the frame shown: the recorded frames after it are dropped
        (a replay becomes a live shot that starts at its frame)."""
        if self.cursor is not None:
            if self.timeline is self.replay:
                self.replay, self.timeline = None, Timeline(self.timeline_mb)
                self.record_frame()
            else:
                self.timeline.drop_after(self.cursor)
        self.cursor, self.playing, self.paused = None, False, False

    def play_step(self):
        """Playback at replay_speed times the shot's frame rate by the wall clock, but at most
        replay_speed recorded frames a displayed frame: a display slower than the frame rate
        shows every frame, slowed down, rather than skipping; it stops, paused, at the end."""
        now = time.perf_counter()
        elapsed = 1.0 / self.frame_rate if self.play_clock is None else now - self.play_clock
        step = self.replay_speed * min(self.frame_rate * elapsed, 1.0)
        position = min(self.play_position + step, self.timeline.last)
        self.playing = position < self.timeline.last
        self.go_to(int(position + 1e-9))
        self.play_position, self.play_clock = position, now   # go_to starts them from the frame shown

    def timeline_panel(self):
        t = self.timeline
        shown = self.shot.frame_index if self.cursor is None else self.cursor
        with self.gui.sub_window("timeline", *self.panels[1]) as g:
            if t is self.replay:
                g.text(f"replay: {len(t)} frames ({(len(t) - 1) / self.frame_rate:.1f} s) from the cache")
            else:
                g.text(f"timeline: {t.seconds:.2f} s held of {t.capacity_seconds:.2f} s "
                       f"({len(t)} of {t.capacity} frames, {t.nbytes / 2 ** 20:.0f} of "
                       f"{t.budget_bytes / 2 ** 20:.0f} MB)")
            if t.last > t.first:
                picked = g.slider_int("frame", shown, t.first, t.last)
                if picked != shown:
                    self.playing = False
                    self.go_to(picked)
                    self.log(f"scrub {self.cursor}")
            self.replay_speed = g.slider_float("replay speed", self.replay_speed, *REPLAY_SPEED_RANGE)
            if g.button("pause replay" if self.playing else "play recorded frames"):
                self.playing = not self.playing
                if self.playing and (self.cursor is None or self.cursor >= t.last):
                    self.go_to(t.first)   # from the start when at the end
            if self.cursor is not None and g.button("resume simulating from here (Space)"):
                self.resume()

    def handle_events(self):
        w = self.window
        for event in w.get_events(ti.ui.PRESS):
            key = event.key
            if key == ti.ui.ESCAPE:
                w.running = False
            elif key == ti.ui.SPACE:
                if self.cursor is not None:
                    self.resume()
                else:
                    self.paused = not self.paused
                self.log("pause" if self.paused else "resume")
            elif key in ("n", "N"):
                if self.cursor is not None and self.cursor < self.timeline.last:
                    self.scrub(1)
                else:
                    self.resume()
                    self.paused, self.step_once = True, True
            elif key in (ti.ui.LEFT, ti.ui.RIGHT):
                self.scrub(-1 if key == ti.ui.LEFT else 1)
            elif key in ("r", "R"):
                self.reset()
            elif key in ("c", "C"):
                self.cycle_camera()
            elif key in ("p", "P"):
                self.screenshot()
            elif key in ("v", "V"):
                self.toggle_recording()
            elif key in ("h", "H"):
                self.show_help = not self.show_help
            elif key in ("o", "O"):
                self.overlay.cycle()
            elif key in ("=", "+", "PageUp"):
                self.shot.camera.zoom(1.0 / ZOOM_STEP)
            elif key in ("-", "_", "PageDown"):
                self.shot.camera.zoom(ZOOM_STEP)
            elif len(key) == 1 and key in "123456789":
                self.switch_scene(int(key) - 1)
            elif key == ti.ui.LMB and not self.over_panel(w.get_cursor_pos()):
                u, v = w.get_cursor_pos()
                if self.cursor is not None:   # a ball thrown into a recorded frame starts a new future
                    self.resume()
                    self.paused = True
                st = self.settings
                self.shot.throw_from_camera(u, v, st["ball_speed"], st["ball_radius"], st["ball_density"])
                self.log("throw")
        cursor = np.array(w.get_cursor_pos())
        dragging = w.is_pressed(ti.ui.RMB) or w.is_pressed(ti.ui.MMB)
        if dragging and self.drag_from is not None:
            du, dv = cursor - self.drag_from
            if w.is_pressed(ti.ui.RMB):
                self.shot.camera.orbit(-ORBIT_SPEED * du, -ORBIT_SPEED * dv * self.res[1] / self.res[0])
            else:
                distance = self.shot.camera.distance
                self.shot.camera.pan(-du * distance, -dv * distance)
        self.drag_from = cursor if dragging else None

    def reset(self):
        """Back to t = 0: a live shot starts a new timeline; a replay goes to its first frame."""
        if self.replay is not None:
            self.playing = False
            self.go_to(self.replay.first)
        else:
            self.shot.reset()
            self.start_timeline()
        self.failure = None
        self.log("reset")

    def cycle_camera(self):
        presets = ("home", "front", "side", "back", "top")
        self.camera_index = (getattr(self, "camera_index", 0) + 1) % len(presets)
        self.shot.camera = self.shot.camera_preset(presets[self.camera_index])

    def over_panel(self, cursor):
        """Whether a click lands on one of the panels (it is theirs, not a throw)."""
        u, v = cursor
        return any(x0 <= u <= x0 + w and 1 - y0 - h <= v <= 1 - y0 for x0, y0, w, h in self.panels)

    def settings_panel(self):
        """Scene, ball, material, features, dust renderer and overlays. Live changes apply at
        once; the rest rebuild the scene (and compile its kernels) when applied."""
        st = self.settings
        x0, y0, w, h = self.panels[-1]
        with self.gui.sub_window("settings", x0, y0, w, h) as g:
            g.text("scene (rebuilds):")
            for k, name in enumerate(SCENES):
                if name != self.shot.scene.name and g.button(f"{k + 1} {name}"):
                    self.switch_scene(k)
                    return
            g.text("ball thrown by a click (live):")
            st["ball_speed"] = g.slider_float("speed m/s", st["ball_speed"], *LIVE_RANGES["ball_speed"])
            st["ball_radius"] = g.slider_float("radius m", st["ball_radius"], *LIVE_RANGES["ball_radius"])
            st["ball_density"] = g.slider_float("density kg/m3", st["ball_density"], *LIVE_RANGES["ball_density"])
            mass = st["ball_density"] * 4.0 / 3.0 * np.pi * st["ball_radius"] ** 3
            g.text(f"mass {mass:.1f} kg")
            g.text("contacts (live):")
            names = ("restitution", "friction", "rolling_friction")
            contact = tuple(st[name] for name in names)
            st["restitution"] = g.slider_float("restitution", st["restitution"], *LIVE_RANGES["restitution"])
            st["friction"] = g.slider_float("friction", st["friction"], *LIVE_RANGES["friction"])
            st["rolling_friction"] = g.slider_float("rolling friction", st["rolling_friction"],
                                                    *LIVE_RANGES["rolling_friction"])
            if tuple(st[name] for name in names) != contact:   # field writes only on a change
                try:  # the stable step follows the contacts; a fixed solver.dt may not allow it
                    self.shot.world.set_parameters(**{name: st[name] for name in names})
                except ConfigError as err:
                    st.update(zip(names, contact))
                    self.notice = f"refused: {err}"  # shown in the stats panel
                    print(f"warning: {err}", file=sys.stderr, flush=True)
            g.text("dust renderer (live):")
            if g.button(f"volume: {st['volume']}"):
                st["volume"] = "slices" if st["volume"] == "hull" else "hull"
                self.shot.set_volume(st["volume"])
                self.overlay.volume = self.shot.volume
            st["samples"] = g.slider_int("samples (0 = default)", st["samples"], 0, 256)
            g.text(f"pace (live): {self.sim_budget_ms():.0f} ms of simulation per frame")
            st["sim_ms"] = g.slider_int("sim ms (0 = auto)", st["sim_ms"], 0, 500)
            self.shot.volume_samples = st["samples"] or None
            if self.spotlight is not None and g.button(f"spotlight: {'on' if st['spotlight'] else 'off'}"):
                st["spotlight"] = not st["spotlight"]
                self.shot.spotlight = self.spotlight if st["spotlight"] else None
            if g.button(f"overlay: {self.overlay.name}"):
                self.overlay.cycle()
            g.text("material and features (rebuild, recompiles):")
            st["youngs_modulus"] = g.slider_float("E (Pa)", st["youngs_modulus"], *REBUILD_RANGES["youngs_modulus"])
            st["strength"] = g.slider_float("strength x", st["strength"], *REBUILD_RANGES["strength"])
            st["dust"] = g.checkbox("dust", st["dust"])
            st["debris"] = g.checkbox("debris (crushing)", st["debris"])
            if g.button("rebuild"):
                self.rebuild()

    def rebuild(self):
        import dataclasses

        from ti_sim.config import replace
        st, scene = self.settings, self.shot.scene
        m, k = scene.material, st["strength"]
        material = replace(m, youngs_modulus=st["youngs_modulus"], restitution=st["restitution"],
                           friction=st["friction"], rolling_friction=st["rolling_friction"],
                           tensile_strain_limit=m.tensile_strain_limit * k,
                           shear_strain_limit=m.shear_strain_limit * k,
                           bending_angle_limit=m.bending_angle_limit * k,
                           twist_angle_limit=m.twist_angle_limit * k)
        self.look = dict(self.look, volume_method=st["volume"], volume_samples=st["samples"] or None)
        kept = dict(st)
        self.replay = None
        self.open_shot(dataclasses.replace(scene, material=material,
                                           dust=replace(scene.dust, enabled=st["dust"]),
                                           crush=replace(scene.crush, enabled=st["debris"])))
        self.settings.update({key: kept[key] for key in ("ball_speed", "ball_radius", "ball_density")})
        self.log("rebuild")

    def log(self, event):
        self.events.append({"frame": self.shot.frame_index, "event": event})

    def _out_path(self, suffix):
        os.makedirs(OUT_DIR, exist_ok=True)
        stamp = time.strftime("%Y%m%d-%H%M%S")
        return os.path.join(OUT_DIR, f"{self.shot.scene.name}_{stamp}_{self.shot.frame_index:05d}{suffix}")

    def screenshot(self):
        """The rendered frame (without the panels) as a PNG under out/."""
        path = self._out_path(".png")
        imageio.imwrite(path, self.shot.raster.to_numpy_rgb8())
        self.log(f"screenshot {path}")

    def toggle_recording(self):
        if self.recorder is None:
            self.recorder = FrameWriter(self._out_path(".mp4"), self.shot.fps)
            self.log(f"record {self.recorder.path}")
        else:
            self.recorder.close()
            self.log(f"stop {self.recorder.path}")
            self.recorder = None

    def sim_budget_ms(self):
        """ms of simulation per displayed frame: the settings slider's value, or (0, auto) what
        the last frame's drawing left of 1 / TARGET_FPS, at least SIM_MIN_MS."""
        if self.settings.get("sim_ms"):
            return float(self.settings["sim_ms"])
        return max(SIM_MIN_MS, 1e3 / TARGET_FPS - self.draw_ms)

    def substep_budget(self):
        """Substeps that fit sim_budget_ms at the last measured cost (None before measuring)."""
        if self.shot.ms_per_substep is None:
            return None
        return max(1, int(self.sim_budget_ms() / max(self.shot.ms_per_substep, 1e-3)))

    def hud(self):
        s = self.shot.world.stats()
        broken = sum(s.bonds_broken.values())
        ms = self.shot.ms
        with self.gui.sub_window("stats", *self.panels[0]) as g:
            realtime = self.shot.last_sim_dt * self.fps  # simulated seconds per wall second
            pace = "STOPPED, R resets" if self.failure else "PAUSED" if self.paused else (f"slow motion x{realtime:.3f}" if realtime < 0.95 else "real time")
            g.text(f"{self.shot.scene.name}  {self.fps:5.1f} fps  t = {s.t:6.2f} s  {pace}")
            if self.failure:
                g.text(self.failure[:110])
            if self.notice:
                g.text(self.notice[:110])
            g.text(f"elements {s.elements_alive} ({s.elements_asleep} asleep)   bonds {s.bonds_intact} "
                   f"intact / {broken} broken")
            g.text(f"sim {ms['sim']:.1f} ms ({self.shot.last_substeps} substeps)  dust {ms['dust']:.1f}  "
                   f"raster {ms['raster']:.1f}  volume {ms['volume']:.1f}  composite {ms['composite']:.1f}  "
                   f"timeline {ms['timeline']:.1f} ms")
            if s.elements_crushed or s.debris_alive:
                g.text(f"crushed {s.elements_crushed}   debris {s.debris_alive}   dust {s.mass_dust:.2f} kg")
            g.text(f"overlay (O): {self.overlay.name}" + ("   REC" if self.recorder else ""))
            g.text("H: keys")
        if self.show_help:
            with self.gui.sub_window("keys", 0.01, 0.33, 0.42, 0.62) as g:
                for key, what in KEYS:
                    g.text(f"{key:12s} {what}")
        if self.shot.control.brittleness is not None:
            self.control_panel()
        self.timeline_panel()
        self.settings_panel()

    def control_panel(self):
        """Control mode and strengths; they take effect on reset (no recompile)."""
        c = self.controls
        with self.gui.sub_window("control (applied on reset)", *self.panels[2]) as g:
            modes = ("hierarchy", "flat", "none")
            if g.button(f"mode: {c['mode']}"):
                c["mode"] = modes[(modes.index(c["mode"]) + 1) % len(modes)]
            c["p0"] = g.slider_float("p0", c["p0"], 0.05, 3.0)
            c["pH"] = max(c["p0"], g.slider_float("pH", c["pH"], 0.05, 5.0))
            c["exponent"] = g.slider_float("n", c["exponent"], 0.25, 4.0)
            c["levels"] = g.slider_int("H", c["levels"], 1, 12)
            c["speed"] = g.slider_float("impact m/s", c["speed"], 0.5, 40.0)
            if g.button("apply and reset"):
                self.shot.set_control(c["mode"], c["p0"], c["pH"], c["exponent"], c["speed"],
                                      c["levels"])
                self.overlay.set_levels(self.shot.control)   # new colours, same kernels
                self.replay = None
                self.reset()

    def loop(self, max_frames=None, screenshot=None, records=None):
        """Run until Esc (or max_frames); `records` (a list) collects each frame's figures
        as render --stats does, plus the paused flag."""
        frames = 0
        last = time.perf_counter()
        while self.window.running:
            if not self.headless:
                self.handle_events()
            self.shot.ms["timeline"] = 0.0
            if self.playing:
                self.play_step()
            elif self.cursor is None and (not self.paused or self.step_once):
                try:
                    self.shot.step(max_substeps=self.substep_budget())
                    self.record_frame()
                except SimulationError as err:  # stop and say why; R resets
                    self.paused, self.failure = True, str(err)
                    self.log(f"stopped: {err}")
                    print(f"{self.shot.scene.name}: stopped: {err}", file=sys.stderr, flush=True)
                self.step_once = False
            else:
                self.shot.hold()
            self.shot.draw()
            present = time.perf_counter()  # the composite: picture, overlay, HUD and show
            if self.recorder is not None:
                self.recorder.append(self.shot.display_image())
            self.canvas.set_image(self.shot.raster.image)
            self.overlay.draw(self.window, self.canvas, self.shot.camera, self.res[0] / self.res[1])
            self.hud()
            frames += 1
            last_frame = max_frames is not None and frames >= max_frames
            if last_frame and screenshot:
                self.window.save_image(screenshot)
            elif not last_frame and not self.headless:
                self.window.show()
                if frames == 1:
                    print(f"{self.shot.scene.name}: window open, H lists the keys", file=sys.stderr,
                          flush=True)
            now = time.perf_counter()
            self.shot.ms["composite"] = 1e3 * (now - present)
            if records is not None:
                records.append(dict(self.shot.record(), paused=self.paused, frame_ms=round(1e3 * (now - last), 3),
                                    projectiles_thrown=self.shot.world.projectiles_used))
            self.fps = 0.9 * self.fps + 0.1 / max(now - last, 1e-6) if frames > 1 else 1.0 / max(now - last, 1e-6)
            self.draw_ms = max(0.0, 1e3 * (now - last) - self.shot.ms["sim"])
            last = now
            if last_frame:
                break
        if screenshot and (max_frames is None or frames < max_frames):
            self.window.save_image(screenshot)
        if self.recorder is not None:
            self.toggle_recording()
