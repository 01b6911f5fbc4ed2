"""Built-in scenes by name: the modules below, then every scenes/*.toml file (scenes/files.py).
Keys 1..9 in the window follow this order. A path to a .toml file names a scene too.

A scene's mesh is made or read when a World is built from it, not on import (the modules import
trimesh inside their mesh functions), so that a command's start, `--help` and a bad argument
do not wait half a second for trimesh and the scipy it loads."""
import glob
import os

from scenes import drop, pillar, spotlight, statue, wall
from scenes.files import load_scene_file

SCENES = {scene.name: scene for scene in (wall.SCENE, drop.SCENE, pillar.SCENE,
                                              spotlight.SCENE, statue.SCENE)}
for _path in sorted(glob.glob(os.path.join(os.path.dirname(os.path.abspath(__file__)), "*.toml"))):
    _scene = load_scene_file(_path)
    SCENES[_scene.name] = _scene
DEFAULT_SCENE = "wall"


def get_scene(name: str):
    """The scene called `name` or in the .toml file `name`; ValueError naming the known ones
    (a bad scene file raises ConfigError)."""
    if name.endswith(".toml"):
        return load_scene_file(name)
    try:
        return SCENES[name]
    except KeyError:
        raise ValueError(f"unknown scene {name!r}; known scenes: {', '.join(SCENES)}, or a "
                         "path to a .toml scene file.") from None
