"""Built-in scenes by name; keys 1..9 in the window follow this order."""
from scenes import drop, pillar, spotlight, statue, wall

SCENES = {scene.name: scene for scene in (wall.SCENE, drop.SCENE, pillar.SCENE,
                                              spotlight.SCENE, statue.SCENE)}
DEFAULT_SCENE = "wall"


def get_scene(name: str):
    """The scene called `name`, or a ValueError naming the known ones."""
    try:
        return SCENES[name]
    except KeyError:
        raise ValueError(f"unknown scene {name!r}; known scenes: {', '.join(SCENES)}.") from None
