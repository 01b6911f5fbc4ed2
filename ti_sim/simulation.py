"""One scene in motion: the World, its dust grid, its debris pool and its projectile schedule,
stepped a display frame at a time.

`Simulation.step_frame` is the one place that sequences the scales: throw the projectiles
due in the frame, advance the elements (and debris) in stable substeps, mark the grid cells
the bodies cover, step the dust. The window, the video renderer and every benchmark call it.
"""
import time
from dataclasses import dataclass

import taichi as ti



class ProjectileSchedule:
    """Throws the scene's projectiles at the start of the frame in which their time falls."""

    def __init__(self, projectiles):
        self.pending = sorted(projectiles, key=lambda p: p.time)
        self.next = 0

    def reset(self):
        self.next = 0

    def due(self, world, frame_end: float):
        while self.next < len(self.pending) and self.pending[self.next].time <= frame_end:
            world.throw(self.pending[self.next])
            self.next += 1


@dataclass(frozen=True)
class FrameStep:
    """What one `step_frame` did: substeps taken, simulated seconds, and wall-clock
    milliseconds of the elements (with debris) and of the dust (0 when it was skipped)."""
    substeps: int
    sim_dt: float
    ms_sim: float
    ms_dust: float


class Simulation:
    """The simulated side of a scene (made by `build.build_simulation`, or from a World of
    your own): `world` holds the elements, bonds, projectiles and debris, `dust` is its
    DustGrid or None, `debris` its DebrisPool or None; `projectiles` are thrown on schedule."""

    def __init__(self, world, projectiles=(), scene=None, packing=None, control=None, seed: int = 0):
        self.world, self.scene, self.packing, self.control, self.seed = world, scene, packing, control, seed
        self.schedule = ProjectileSchedule(projectiles)

    @property
    def dust(self):
        return self.world.dust

    @property
    def debris(self):
        return self.world.debris if self.world.crushing else None

    @property
    def time(self) -> float:
        return self.world.time

    def set_projectiles(self, projectiles):
        """Replace the schedule (from the next reset on)."""
        self.schedule = ProjectileSchedule(projectiles)

    def reset(self):
        """Back to the settled state at t = 0, no dust, the schedule from its start."""
        self.world.reset()
        if self.dust is not None:
            self.dust.clear()
        self.schedule.reset()

    def snapshot(self) -> dict:
        """Everything the next frames depend on, on the host: the world, the dust grid and the
        schedule's place. `restore` returns to it, and the frames after it are then those of
        the run it was taken from, bit for bit (ti_sim/timeline.py keeps these)."""
        return {"world": self.world.snapshot(), "dust": None if self.dust is None else self.dust.snapshot(),
                "schedule_next": self.schedule.next}

    def restore(self, snapshot: dict):
        self.world.restore(snapshot["world"])
        if self.dust is not None:
            self.dust.restore(snapshot["dust"])
        self.schedule.next = snapshot["schedule_next"]

    def step_frame(self, frame_dt: float, max_substeps: int | None = None,
                   dt_max: float | None = None) -> FrameStep:
        """Advance by one display frame of `frame_dt` seconds, or by at most `max_substeps`
        substeps of it (slow motion instead of a stall), in substeps of at most `dt_max`
        (default: the solver's stable step); the dust grid is stepped by the time actually
        simulated, and not at all before it first holds dust."""
        world, dust = self.world, self.dust
        start = time.perf_counter()
        before = world.time
        self.schedule.due(world, world.time + frame_dt)
        substeps = world.advance(frame_dt, max_substeps=max_substeps, dt_max=dt_max)
        ti.sync()
        ms_sim = 1e3 * (time.perf_counter() - start)
        ms_dust = 0.0
        if dust is not None and dust.has_dust():
            start = time.perf_counter()
            dust.mark_solids(world)
            dust.step(world.time - before)
            ti.sync()
            ms_dust = 1e3 * (time.perf_counter() - start)
        return FrameStep(substeps=substeps, sim_dt=world.time - before, ms_sim=ms_sim, ms_dust=ms_dust)
