"""`pillar`: a stone column hit hard at mid-height, crushing its middle into debris and dust."""
from scenes.base import FRAGMENT_ROLLING_FRICTION, Scene
from ti_sim.config import CrushConfig, DustConfig, MaterialConfig, Projectile


def pillar_mesh():
    import trimesh
    column = trimesh.creation.box(extents=(0.6, 2.4, 0.6))
    column.apply_translation((0.0, 1.2, 0.0))
    return column


SCENE = Scene(
    name="pillar",
    summary="a 2.4 m stone column struck at mid-height by a fast ball that crushes its middle into debris",
    mesh=pillar_mesh,
    spacing=0.08,
    material=MaterialConfig(density=2400.0, youngs_modulus=5.0e7, tensile_strain_limit=2.0e-3,
                            shear_strain_limit=8.0e-3, bending_angle_limit=0.04,
                            twist_angle_limit=0.05, restitution=0.3, friction=0.6,
                            rolling_friction=FRAGMENT_ROLLING_FRICTION),
    # crushing needs compression far beyond the tensile limits: it happens where the ball lands
    crush=CrushConfig(enabled=True, surface_energy=1.0, distribution_modulus=0.8, dust_size=0.006),
    dust=DustConfig(enabled=True),
    projectiles=(Projectile(position=(0.0, 1.2, -1.2), velocity=(0.0, 0.0, 22.0), radius=0.25,
                            time=0.02),),
    anchor_below=0.08,
    settle_time=0.1,
    camera_eye=(2.6, 1.8, -3.2),
    camera_target=(0.0, 1.1, 0.0),
    surface_color=(0.68, 0.66, 0.62),
    crack_color=(0.9, 0.86, 0.78),
)
