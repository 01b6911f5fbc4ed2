"""`wall`: a brick-red wall anchored at its base, smashed by a steel ball (the default)."""
import os

from scenes.base import FRAGMENT_ROLLING_FRICTION, Scene
from ti_sim.config import ControlConfig, CrushConfig, DustConfig, MaterialConfig, Projectile

MAP = os.path.join(os.path.dirname(os.path.dirname(os.path.abspath(__file__))), "assets", "wall_map.png")

WIDTH, HEIGHT, THICKNESS = 4.0, 2.5, 0.3


def wall_mesh():
    import trimesh
    box = trimesh.creation.box(extents=(WIDTH, HEIGHT, THICKNESS))
    box.apply_translation((0.0, HEIGHT / 2, 0.0))
    return box


SCENE = Scene(
    name="wall",
    summary="a 4 x 2.5 m wall of 3,000 bonded elements anchored at its base, smashed by a steel ball",
    mesh=wall_mesh,
    spacing=0.1,
    # brittle in tension, tough in shear: cracks run through the wall and it breaks into
    # chunks instead of being punched through element by element
    material=MaterialConfig(density=2000.0, youngs_modulus=5.0e7, tensile_strain_limit=0.7e-3,
                            shear_strain_limit=8.0e-3, bending_angle_limit=0.03,
                            twist_angle_limit=0.04, restitution=0.3, friction=0.6,
                            rolling_friction=FRAGMENT_ROLLING_FRICTION),
    # only the elements the ball hammers crush (a few dozen); the rest breaks by its bonds
    crush=CrushConfig(enabled=True, surface_energy=4.0),
    dust=DustConfig(enabled=True),
    # a hard disc painted beside where the ball strikes: `--control hierarchy` keeps it whole
    control=ControlConfig(mode="none", map=MAP, map_axis="z"),
    projectiles=(Projectile(position=(0.3, 1.2, -1.5), velocity=(0.0, 0.3, 8.0), radius=0.4,
                            time=0.05),),
    anchor_below=0.1,
    settle_time=0.15,
    camera_eye=(4.5, 2.4, -6.5),
    camera_target=(0.0, 1.1, 0.0),
)
