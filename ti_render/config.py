"""The lighting a scene chooses, as plain values the renderer takes (no Taichi here)."""
from dataclasses import dataclass

SKY_ZENITH = (0.30, 0.48, 0.78)
"""Default sky colour straight up, linear RGB."""
SKY_HORIZON = (0.70, 0.78, 0.88)
"""Default sky colour at the horizon, linear RGB; distant surfaces fade to it."""
SUN_DIRECTION = (0.45, 0.85, 0.3)
"""Default direction from the scene towards the sun."""
SUN_INTENSITY = 1.8
AMBIENT = 0.55


@dataclass(frozen=True)
class Spot:
    """A spotlight: it shines from `position` towards `target` in a cone of half angle
    cone_deg that fades to dark over softness_deg more; fragments, debris and balls cast
    shadows from it onto each other, the ground and through the dust (light shafts)."""
    position: tuple
    target: tuple
    cone_deg: float = 16.0
    softness_deg: float = 3.0
    intensity: float = 6.0
    shadow_res: int = 1024


@dataclass(frozen=True)
class Lighting:
    """The sun (a directional key light with its shadow map), ambient light, the sky's
    colours (linear RGB), and an optional spotlight."""
    sun_direction: tuple = SUN_DIRECTION
    """Points from the scene towards the sun."""
    sun_intensity: float = SUN_INTENSITY
    ambient: float = AMBIENT
    sky_zenith: tuple = SKY_ZENITH
    sky_horizon: tuple = SKY_HORIZON
    spot: Spot | None = None
