"""`statue`: a figure with its arms held out, painted hard in the arms and head and brittle in
the body, struck in the chest: with the hierarchy of strengths the statue keeps its head and
arms; with the map applied flat they break off."""
import functools
import os

from scenes.base import FRAGMENT_ROLLING_FRICTION, Scene
from ti_sim.config import ControlConfig, CrushConfig, MaterialConfig, Projectile

ASSETS = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "assets")
SPEED = 4.0
"""Speed of the scene's ball, m/s: a weak impact, where the hierarchy keeps the head and arms
on the statue and the flat map loses them (bench control sweeps it)."""


@functools.lru_cache(maxsize=1)
def _mesh():
    import trimesh
    return trimesh.load(os.path.join(ASSETS, "statue.obj"), force="mesh", process=True)


def statue_mesh():
    return _mesh().copy()


def ball(speed=SPEED):
    return Projectile(position=(0.0, 0.85, -1.0), velocity=(0.0, 0.0, float(speed)), radius=0.16,
                      density=7800.0, time=0.02)


SCENE = Scene(
    name="statue",
    summary="a statue with arms held out, painted hard in the arms and head, struck in the chest",
    mesh=statue_mesh,
    spacing=0.055,
    # limits high enough for the soft material to carry the arms' own weight at p0
    material=MaterialConfig(density=2400.0, youngs_modulus=5.0e7, tensile_strain_limit=4.5e-3,
                            shear_strain_limit=1.8e-2, bending_angle_limit=0.09,
                            twist_angle_limit=0.12, restitution=0.3, friction=0.6,
                            # the hierarchy's levels are set for bonds whose shear strength does
                            # not grow with compression: at the default 10, shear-proof bonds
                            # under the ball pass the blow on and the shoulders split at 4 m/s
                            compressive_strength_ratio=1.0,
                            rolling_friction=FRAGMENT_ROLLING_FRICTION),
    crush=CrushConfig(enabled=False),
    control=ControlConfig(mode="hierarchy", map=os.path.join(ASSETS, "statue_map.png"),
                          map_axis="z", p0=0.4, pH=1.6, exponent=2.0, levels=6),
    projectiles=(ball(),),
    anchor_below=0.06,
    settle_time=0.1,
    camera_eye=(1.6, 1.5, -3.4),
    camera_target=(0.0, 0.85, 0.0),
    surface_color=(0.80, 0.78, 0.72),
    crack_color=(0.62, 0.46, 0.36),
)
