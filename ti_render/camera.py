"""Orbit camera for the destruction viewer.

Plain Python/numpy state (no Taichi fields), so it can be changed freely between
frames; the rasterizer reads it through `basis()` and `fov_y_deg`.
"""

import math

import numpy as np


def _normalized(v):
    v = np.asarray(v, dtype=np.float64)
    length = float(np.linalg.norm(v))
    if length < 1e-12:
        raise ValueError("cannot normalise a zero-length vector")
    return v / length


class Camera:
    """Perspective camera looking from `eye` at `target`, Y up.

    Orbit/zoom/pan keep `target` as the pivot, as in most 3D viewers.
    """

    # Keep away from straight up/down: there the yaw is undefined and the
    # basis built from `up` degenerates.
    MAX_PITCH_DEG = 89.0

    def __init__(self, eye=(4.0, 3.0, 6.0), target=(0.0, 0.5, 0.0), up=(0.0, 1.0, 0.0),
                 fov_y_deg=50.0, near=0.05, min_distance=0.2, max_distance=500.0):
        self.eye = np.asarray(eye, dtype=np.float64).copy()
        self.target = np.asarray(target, dtype=np.float64).copy()
        self.up = np.asarray(up, dtype=np.float64).copy()
        self.fov_y_deg = float(fov_y_deg)
        self.near = float(near)
        self.min_distance = float(min_distance)
        self.max_distance = float(max_distance)

    def __repr__(self):
        return (f"Camera(eye={self.eye.tolist()}, target={self.target.tolist()}, "
                f"up={self.up.tolist()}, fov_y_deg={self.fov_y_deg})")

    def copy(self):
        return Camera(self.eye, self.target, self.up, self.fov_y_deg, self.near,
                      self.min_distance, self.max_distance)

    @property
    def distance(self):
        return float(np.linalg.norm(self.eye - self.target))

    def _spherical(self):
        offset = self.eye - self.target
        dist = float(np.linalg.norm(offset))
        yaw = math.atan2(offset[0], offset[2])
        pitch = math.asin(max(-1.0, min(1.0, offset[1] / max(dist, 1e-12))))
        return dist, yaw, pitch

    def _set_spherical(self, dist, yaw, pitch):
        cos_p = math.cos(pitch)
        offset = np.array([dist * cos_p * math.sin(yaw), dist * math.sin(pitch),
                           dist * cos_p * math.cos(yaw)])
        self.eye = self.target + offset

    def orbit(self, d_yaw, d_pitch):
        """Rotate the eye around the target; angles in radians."""
        dist, yaw, pitch = self._spherical()
        limit = math.radians(self.MAX_PITCH_DEG)
        pitch = max(-limit, min(limit, pitch + d_pitch))
        self._set_spherical(dist, yaw + d_yaw, pitch)

    def zoom(self, factor):
        """Scale the eye-target distance by `factor` (<1 moves closer)."""
        dist, yaw, pitch = self._spherical()
        dist = max(self.min_distance, min(self.max_distance, dist * float(factor)))
        self._set_spherical(dist, yaw, pitch)

    def pan(self, dx, dy):
        """Shift eye and target sideways/up; dx, dy are fractions of the distance,
        so a mouse drag moves the scene by a similar screen amount at any zoom."""
        _, _, right, up = self.basis()
        shift = (right.astype(np.float64) * dx + up.astype(np.float64) * dy) * self.distance
        self.eye = self.eye + shift
        self.target = self.target + shift

    def basis(self):
        """(eye, forward, right, up) as float32 arrays; right-handed, unit length."""
        forward = _normalized(self.target - self.eye)
        right = np.cross(forward, self.up)
        if np.linalg.norm(right) < 1e-9:
            # Looking along `up`: pick any perpendicular so the basis stays valid.
            right = np.cross(forward, np.array([0.0, 0.0, 1.0]))
        right = _normalized(right)
        up = np.cross(right, forward)
        return (self.eye.astype(np.float32), forward.astype(np.float32),
                right.astype(np.float32), up.astype(np.float32))

    def tan_half_fov(self):
        return math.tan(math.radians(self.fov_y_deg) * 0.5)

    def ray_through(self, u, v, aspect):
        """World ray through screen point (u, v) in [0,1]^2, v = 0 at the bottom.

        Returns (origin, unit direction) as float32 arrays; matches the
        rasterizer's projection, so pixel centre (i+0.5)/W, (j+0.5)/H hits pixel (i, j).
        """
        eye, forward, right, up = (a.astype(np.float64) for a in self.basis())
        tan_y = self.tan_half_fov()
        x = (2.0 * u - 1.0) * tan_y * aspect
        y = (2.0 * v - 1.0) * tan_y
        direction = _normalized(forward + x * right + y * up)
        return eye.astype(np.float32), direction.astype(np.float32)
