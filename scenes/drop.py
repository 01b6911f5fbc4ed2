"""`drop`: a tilted stone slab dropped from 2 m that breaks where it lands."""
import numpy as np

from scenes.base import FRAGMENT_ROLLING_FRICTION, Scene
from ti_sim.config import MaterialConfig


def slab_mesh():
    import trimesh
    slab = trimesh.creation.box(extents=(2.0, 0.3, 0.8))
    slab.apply_transform(trimesh.transformations.rotation_matrix(np.radians(25.0), (0, 0, 1)))
    slab.apply_transform(trimesh.transformations.rotation_matrix(np.radians(10.0), (1, 0, 0)))
    slab.apply_translation((0.0, 2.2, 0.0))
    return slab


SCENE = Scene(
    name="drop",
    summary="a tilted 2 m stone slab dropped from 2 m onto the ground, breaking on impact",
    mesh=slab_mesh,
    spacing=0.07,
    # an impact strains the soft interactive material ~v/c, far more than real stone, so the
    # limits are raised by about sqrt(E_stone / E): the same breaking pattern at this stiffness
    material=MaterialConfig(density=2500.0, youngs_modulus=5.0e7, tensile_strain_limit=8.0e-3,
                            shear_strain_limit=2.0e-2, bending_angle_limit=0.06,
                            twist_angle_limit=0.08, restitution=0.2, friction=0.7,
                            rolling_friction=FRAGMENT_ROLLING_FRICTION),
    camera_eye=(2.6, 1.7, -3.4),
    camera_target=(0.0, 0.5, 0.0),
    surface_color=(0.74, 0.62, 0.45),
    crack_color=(0.9, 0.84, 0.72),
)
