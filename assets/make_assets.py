"""Generates the committed assets: the `statue` and `ring` meshes and the brittleness maps of
`statue` and `wall`. Run from the repository root: python assets/make_assets.py

Maps follow the project's convention (README, "Control"): red = hard, blue = brittle.
"""
import os

import imageio.v3 as iio
import manifold3d as mf
import numpy as np
import trimesh

HERE = os.path.dirname(os.path.abspath(__file__))

# statue, metres, y up, facing -z, standing on y = 0
LEGS = (0.56, 0.50, 0.34)          # block of the legs, width x height x depth
TORSO = (0.56, 0.66, 0.32)
SHOULDER_Y = 1.04                  # height of the arms' axis
ARM_RADIUS, ARM_REACH = 0.085, 0.92  # arms held out sideways to |x| = ARM_REACH
HEAD_Y, HEAD_RADIUS = 1.36, 0.16
NECK_RADIUS = 0.08


def box(size, centre):
    return mf.Manifold.cube(size, center=True).translate(centre)


def statue_mesh() -> trimesh.Trimesh:
    legs = box(LEGS, (0.0, LEGS[1] / 2, 0.0))
    torso = box(TORSO, (0.0, LEGS[1] + TORSO[1] / 2, 0.0))
    arms = mf.Manifold.cylinder(2 * ARM_REACH, ARM_RADIUS, ARM_RADIUS, 24, center=True)
    arms = arms.rotate((0.0, 90.0, 0.0)).translate((0.0, SHOULDER_Y, 0.0))
    neck = mf.Manifold.cylinder(0.16, NECK_RADIUS, NECK_RADIUS, 20, center=True)
    neck = neck.rotate((90.0, 0.0, 0.0)).translate((0.0, LEGS[1] + TORSO[1] + 0.05, 0.0))
    head = mf.Manifold.sphere(HEAD_RADIUS, 32).translate((0.0, HEAD_Y, 0.0))
    body = legs + torso + arms + neck + head
    m = body.to_mesh()
    mesh = trimesh.Trimesh(np.asarray(m.vert_properties)[:, :3], np.asarray(m.tri_verts),
                           process=True)
    assert mesh.is_watertight
    return mesh


def statue_map(mesh, size=256) -> np.ndarray:
    """Front view (projected along z over the statue's x-y bounds): arms and head red (hard),
    torso and legs blue (brittle)."""
    lo, hi = mesh.bounds[0], mesh.bounds[1]
    u = lo[0] + (np.arange(size) + 0.5) / size * (hi[0] - lo[0])          # columns: x
    v = hi[1] - (np.arange(size) + 0.5) / size * (hi[1] - lo[1])          # rows: y, top first
    X, Y = np.meshgrid(u, v)
    hard = (np.abs(X) > TORSO[0] / 2 + 0.02) | (Y > LEGS[1] + TORSO[1] + 0.02)
    img = np.zeros((size, size, 3), np.uint8)
    img[hard] = (220, 30, 30)
    img[~hard] = (30, 30, 220)
    return img


def wall_map(size=256) -> np.ndarray:
    """A hard red disc (0.8 m across, left of where the wall's ball strikes) in a brittle
    blue wall (4 x 2.5 m, seen along z)."""
    width, height = 4.0, 2.5
    u = -width / 2 + (np.arange(size) + 0.5) / size * width
    v = height - (np.arange(size) + 0.5) / size * height
    X, Y = np.meshgrid(u, v)
    disc = (X + 0.8) ** 2 + (Y - 1.3) ** 2 < 0.4 ** 2
    img = np.zeros((size, size, 3), np.uint8)
    img[disc] = (220, 30, 30)
    img[~disc] = (30, 30, 220)
    return img


def ring_mesh() -> trimesh.Trimesh:
    """A ring (torus) standing on its rim, for the `ring` scene file."""
    ring = trimesh.creation.torus(major_radius=0.8, minor_radius=0.22, major_sections=48,
                                  minor_sections=16)
    return ring   # its axis is z: it stands upright facing the camera


def main():
    ring_mesh().export(os.path.join(HERE, "ring.obj"))
    mesh = statue_mesh()
    mesh.export(os.path.join(HERE, "statue.obj"))
    iio.imwrite(os.path.join(HERE, "statue_map.png"), statue_map(mesh))
    iio.imwrite(os.path.join(HERE, "wall_map.png"), wall_map())
    print(f"statue: {len(mesh.vertices)} vertices, {len(mesh.faces)} faces, "
          f"bounds {mesh.bounds.round(3).tolist()}, volume {mesh.volume:.4f} m^3")


if __name__ == "__main__":
    main()
