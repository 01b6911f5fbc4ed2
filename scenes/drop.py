"""`drop`: a tilted stone slab dropped from 2 m that breaks where it lands."""
import numpy as np
import trimesh

from scenes.base import Scene
from ti_sim.config import MaterialConfig


def slab_mesh():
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
    material=MaterialConfig(density=2500.0, youngs_modulus=5.0e7, tensile_strain_limit=1.0e-3,
                            shear_strain_limit=2.0e-3, bending_angle_limit=0.012,
                            twist_angle_limit=0.02, restitution=0.2, friction=0.7),
    camera_eye=(3.5, 2.0, -4.5),
    camera_target=(0.0, 0.8, 0.0),
    surface_color=(0.55, 0.56, 0.6),
    crack_color=(0.8, 0.8, 0.76),
)
