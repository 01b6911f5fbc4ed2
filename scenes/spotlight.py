"""`spotlight`: a dark, hazy room; a spotlight shines down through the dust onto a column that a
ball shatters in the beam: light shafts and the shadows of fragments."""
from scenes.base import FRAGMENT_ROLLING_FRICTION, Scene
from ti_render.config import Lighting, Spot
from ti_sim.config import CrushConfig, DustConfig, MaterialConfig, Projectile

DARK = (0.004, 0.004, 0.006)


def column_mesh():
    import trimesh
    column = trimesh.creation.box(extents=(0.5, 1.6, 0.5))
    column.apply_translation((0.0, 0.8, 0.0))
    return column


SCENE = Scene(
    name="spotlight",
    summary="a dark hazy room: a spotlight through the dust onto a column shattered in the beam",
    mesh=column_mesh,
    spacing=0.07,
    material=MaterialConfig(density=2200.0, youngs_modulus=5.0e7, tensile_strain_limit=1.0e-3,
                            shear_strain_limit=8.0e-3, bending_angle_limit=0.03,
                            twist_angle_limit=0.04, restitution=0.3, friction=0.6,
                            rolling_friction=FRAGMENT_ROLLING_FRICTION),
    crush=CrushConfig(enabled=True, surface_energy=2.0),
    # a closed room holding a thin haze that settles slowly: the beam shows from the start
    dust=DustConfig(enabled=True, room=True, haze=0.3, padding=2.0, height=4.0,
                    dissipation=0.02),
    projectiles=(Projectile(position=(-1.6, 1.1, 0.0), velocity=(9.0, 0.5, 0.0), radius=0.2,
                            time=0.4),),
    anchor_below=0.08,
    settle_time=0.1,
    lighting=Lighting(sun_direction=(0.3, 0.9, -0.3), sun_intensity=0.05, ambient=0.05,
                      sky_zenith=DARK, sky_horizon=DARK,
                      spot=Spot(position=(2.6, 4.3, 0.6), target=(0.0, 0.4, 0.0), cone_deg=18.0,
                                softness_deg=3.0, intensity=2.2)),
    camera_eye=(0.8, 1.7, -4.6),
    camera_target=(0.0, 1.4, 0.0),
    camera_fov=55.0,
    surface_color=(0.70, 0.68, 0.64),
    crack_color=(0.9, 0.86, 0.78),
)
