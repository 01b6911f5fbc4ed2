"""Control of the broken shape: a painted brittleness map steers a hierarchy
of spring strengths, so an object breaks where the user asked, at every impact strength.

Brittleness b in [0, 1] per element (0 = hard, 1 = brittle) comes from
* an image projected onto the object along an axis (`project_map`): colour maps read red as
  hard and blue as brittle, b = (1 + blue - red) / 2; greyscale maps (all channels equal)
  read as b directly (white = brittle); each element averages the pixels under its
  footprint (a square of its diameter);
* or the mesh's own vertex colours or UV texture (`mesh_brittleness`), same convention, taken
  at the surface vertex nearest to each element.

Hierarchy (`hierarchy_levels`): recursive bisection of the element centres. Level 0 is the
whole object; a group at level l is cut in two by an axis-aligned plane chosen among its
5-95 % quantiles on each axis for the lowest score: the hardness of the elements within one
spacing of the plane and small penalties for cuts far from the median or across a short
extent. So boundaries run through brittle regions and a hard region stays in one group with
the brittle material around it until a cut passes beside it. Groups with brittle elements split down to
level H; a group of hard elements (b < hard_cutoff, all but 2 %) is never split, so a hard
region stays one group and brittle regions split to more levels than hard ones. A bond's level
h is the level of the group whose cut separates its two elements (0 for the first cut);
bonds never separated get H. Its break limits are multiplied by

    p = [p0 + (pH - p0) (h / H)^n] * m(b),   m(b) = 1 - (1 - p0 / pH) b

(p0 < pH: coarse boundaries break first), b the bond's mean brittleness: the level
factor, and the map's own weakening of brittle material, so that painted hard parts are as
strong as the finest level at any impact. Flat control (the alternative that fails to
keep hard parts) is p = pH m(b) = pH + (p0 - pH) b: the same map factor with the hierarchy removed
(every bond as if never separated), so comparing the two isolates what the hierarchy does.
"""
import os

import numpy as np

from .config import ConfigError

HARD_GROUP_BRITTLE_SHARE = 0.02
"""A group whose share of brittle elements is below this counts as hard and is not split."""
CUT_CLEARANCE = 3.0
"""A cut is scored by the hardness of the elements within this many spacings of its plane,
so it keeps that clearance from hard regions: they stay in one group together with the
brittle material around them (a statue's arm keeps its shoulder)."""
CUT_BALANCE = 0.2
"""Penalty per unit of |quantile - 0.5| of a cut, against cuts that shave off slivers."""
CUT_SHORT_AXIS = 0.1
"""Penalty of cuts across shorter extents (1 - extent / longest extent): bisect lengthwise."""

ATTACHED_FACTOR = 2.0
"""A hard region counts as still attached (it did not break off) when the fragment holding
most of it has at least this many times its elements."""

MAP_AXES = {"x": (2, 1), "y": (0, 2), "z": (0, 1)}
"""Projection axis -> (world axis along the image columns, world axis along its rows); rows
run from the largest coordinate at the top to the smallest at the bottom."""


# ------------------------------------------------------------------------------ the map
def brittleness_from_pixels(pixels: np.ndarray, source: str) -> np.ndarray:
    """(H, W) brittleness in [0, 1] from an image array (grey, grey+alpha, RGB or RGBA)."""
    a = np.asarray(pixels)
    if a.dtype == np.bool_:
        a = a.astype(np.float64)
    elif np.issubdtype(a.dtype, np.integer):
        a = a.astype(np.float64) / float(np.iinfo(a.dtype).max)
    elif np.issubdtype(a.dtype, np.floating):
        a = np.clip(a.astype(np.float64), 0.0, 1.0)
    else:
        raise ConfigError(f"brittleness map {source}: pixels of type {a.dtype} are not an image; "
                          "use a PNG or any image imageio reads.")
    if a.ndim == 3 and a.shape[2] in (1, 2):
        a = a[..., 0]
    if a.ndim == 2:
        grey = a
    elif a.ndim == 3 and a.shape[2] in (3, 4):
        rgb = a[..., :3]
        if np.allclose(rgb[..., 0], rgb[..., 1], atol=1 / 255) and \
                np.allclose(rgb[..., 1], rgb[..., 2], atol=1 / 255):
            grey = rgb.mean(-1)
        else:
            grey = 0.5 * (1.0 + rgb[..., 2] - rgb[..., 0])
    else:
        raise ConfigError(f"brittleness map {source}: an image of shape {a.shape} is not a "
                          "single 2D picture; use a greyscale, RGB or RGBA image.")
    if grey.size == 0 or min(grey.shape) < 1:
        raise ConfigError(f"brittleness map {source} is empty (0 pixels).")
    return grey


def load_map(path: str) -> np.ndarray:
    """Read an image file into (H, W) brittleness; one-sentence ConfigError when it cannot."""
    if not os.path.isfile(path):
        raise ConfigError(f"brittleness map {path!r} does not exist.")
    import imageio.v3 as iio
    try:
        pixels = iio.imread(path)
    except Exception:  # imageio raises several types for unreadable files
        raise ConfigError(f"brittleness map {path!r} is not an image imageio can read; "
                          "use a PNG, JPEG or another image format.") from None
    if pixels.ndim == 4 and pixels.shape[0] == 1:   # a one-frame stack
        pixels = pixels[0]
    return brittleness_from_pixels(pixels, repr(path))


def project_map(brittleness: np.ndarray, positions: np.ndarray, radii: np.ndarray,
                axis: str, lower, upper) -> np.ndarray:
    """Per-element brittleness: the image stretched over the object's bounds [lower, upper]
    seen along `axis`, averaged over each element's footprint (a square of its diameter)."""
    if axis not in MAP_AXES:
        raise ConfigError(f"map axis must be one of x, y, z, got {axis!r}.")
    cu, cv = MAP_AXES[axis]
    rows, cols = brittleness.shape
    lower, upper = np.asarray(lower, np.float64), np.asarray(upper, np.float64)
    span_u = max(upper[cu] - lower[cu], 1e-9)
    span_v = max(upper[cv] - lower[cv], 1e-9)
    # continuous pixel coordinates of the footprint's corners
    x = (positions[:, cu] - lower[cu]) / span_u * cols
    y = (upper[cv] - positions[:, cv]) / span_v * rows
    rx = radii / span_u * cols
    ry = radii / span_v * rows
    sat = np.zeros((rows + 1, cols + 1))
    sat[1:, 1:] = brittleness.cumsum(0).cumsum(1)
    x0 = np.clip(np.floor(x - rx), 0, cols - 1).astype(int)
    x1 = np.clip(np.ceil(x + rx), x0 + 1, cols).astype(int)
    y0 = np.clip(np.floor(y - ry), 0, rows - 1).astype(int)
    y1 = np.clip(np.ceil(y + ry), y0 + 1, rows).astype(int)
    total = sat[y1, x1] - sat[y0, x1] - sat[y1, x0] + sat[y0, x0]
    return (total / ((x1 - x0) * (y1 - y0))).astype(np.float32)


def mesh_brittleness(mesh, positions: np.ndarray) -> np.ndarray | None:
    """Brittleness from the mesh's vertex colours or UV texture, at the surface vertex nearest
    each element; None when the mesh carries neither."""
    from scipy.spatial import cKDTree
    visual = getattr(mesh, "visual", None)
    colours = None
    if visual is not None and visual.kind == "vertex":
        colours = np.asarray(visual.vertex_colors)[:, :3]
    elif visual is not None and visual.kind == "texture" and getattr(visual, "uv", None) is not None:
        image = getattr(visual.material, "image", None) or getattr(visual.material, "baseColorTexture", None)
        if image is not None:
            tex = np.asarray(image.convert("RGB"))
            uv = np.asarray(visual.uv) % 1.0
            px = np.clip((uv[:, 0] * tex.shape[1]).astype(int), 0, tex.shape[1] - 1)
            py = np.clip(((1.0 - uv[:, 1]) * tex.shape[0]).astype(int), 0, tex.shape[0] - 1)
            colours = tex[py, px]
    if colours is None or len(colours) != len(mesh.vertices):
        return None
    per_vertex = brittleness_from_pixels(colours[None, :, :], "from the mesh colours")[0]
    _, nearest = cKDTree(np.asarray(mesh.vertices)).query(positions)
    return per_vertex[nearest].astype(np.float32)


# ------------------------------------------------------------------------------ hierarchy
def hierarchy_levels(positions: np.ndarray, bonds: np.ndarray, brittleness: np.ndarray,
                     levels: int, spacing: float, hard_cutoff: float = 0.35):
    """(bond levels (B,) int in [0, levels], group label per element per level (levels+1, N)).

    See the module docstring for the splitting rule."""
    n = len(positions)
    labels = np.zeros((levels + 1, n), np.int64)
    groups = [np.arange(n)]
    for level in range(levels):
        next_groups = []
        for g in groups:
            halves = _split(positions[g], brittleness[g], level, levels, spacing, hard_cutoff)
            if halves is None:
                next_groups.append(g)
            else:
                next_groups.extend([g[halves], g[~halves]])
        for k, g in enumerate(next_groups):
            labels[level + 1, g] = k
        groups = next_groups
    i, j = bonds[:, 0], bonds[:, 1]
    differs = labels[1:, i] != labels[1:, j]          # (levels, B): apart after cut `level`
    first = np.where(differs.any(0), differs.argmax(0), levels)
    return first.astype(np.int32), labels


def _split(points, b, level, levels, spacing, hard_cutoff):
    """Boolean mask of one half of the group, or None when the group stays whole."""
    brittle = b >= hard_cutoff
    if len(points) < 2 or brittle.mean() < HARD_GROUP_BRITTLE_SHARE:
        return None
    extent = np.ptp(points, axis=0)
    best, best_score = None, np.inf
    for axis in range(3):
        x = points[:, axis]
        for q in np.linspace(0.05, 0.95, 19):
            cut = float(np.quantile(x, q))
            near = np.abs(x - cut) < CUT_CLEARANCE * spacing
            left = x < cut
            if not near.any() or left.all() or not left.any():
                continue
            if (~brittle[near]).mean() > HARD_GROUP_BRITTLE_SHARE:
                continue   # too close to a hard region: it keeps its surroundings
            score = float((1.0 - b[near]).mean()) + CUT_BALANCE * abs(q - 0.5) \
                + CUT_SHORT_AXIS * (1.0 - extent[axis] / extent.max())
            if score < best_score:
                best, best_score = left, score
    return best


def map_factor(bond_brittleness, p0: float, pH: float) -> np.ndarray:
    """The map's weakening of brittle material: 1 for hard bonds (b = 0), p0 / pH for fully
    brittle ones (b = 1), linear between."""
    return 1.0 - (1.0 - p0 / pH) * np.asarray(bond_brittleness, np.float64)


def strength_scale(mode: str, bond_levels, bond_brittleness, p0: float, pH: float,
                   exponent: float, levels: int) -> np.ndarray:
    """Per-bond multiplier p of the break limits for control `mode`: the level's
    p0 + (pH - p0) (h/H)^n times the map factor (hierarchy), pH times the map factor (flat:
    every bond as if never separated), or 1 (none)."""
    if mode == "none":
        return np.ones(len(bond_levels), np.float32)
    m = map_factor(bond_brittleness, p0, pH)
    if mode == "flat":
        return (pH * m).astype(np.float32)
    h = np.asarray(bond_levels, np.float64) / levels
    return ((p0 + (pH - p0) * h ** exponent) * m).astype(np.float32)


# ------------------------------------------------------------------------------ measures
def fragments(n_elements: int, bonds: np.ndarray, intact: np.ndarray) -> np.ndarray:
    """Fragment label per element: connected components of the intact bonds."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components
    kept = bonds[np.asarray(intact, bool)]
    graph = coo_matrix((np.ones(len(kept)), (kept[:, 0], kept[:, 1])), shape=(n_elements, n_elements))
    return connected_components(graph, directed=False)[1]


def hard_regions(bonds: np.ndarray, brittleness: np.ndarray, hard_cutoff: float = 0.35,
                 min_elements: int = 3) -> list:
    """Element index arrays of the connected regions the map marks hard (b < hard_cutoff)."""
    hard = brittleness < hard_cutoff
    inside = hard[bonds[:, 0]] & hard[bonds[:, 1]]
    labels = fragments(len(brittleness), bonds, inside)
    regions = [np.nonzero((labels == k) & hard)[0] for k in np.unique(labels[hard])]
    return sorted((r for r in regions if len(r) >= min_elements), key=len, reverse=True)


def weighted_median_size(sizes) -> float:
    """Element-weighted median fragment size (d50): half the elements lie in fragments at
    least this large. Unlike the plain median it is not swamped by single-element chips."""
    sizes = np.sort(np.asarray(sizes))[::-1]
    if len(sizes) == 0:
        return 0.0
    cumulative = np.cumsum(sizes)
    return float(sizes[np.searchsorted(cumulative, 0.5 * cumulative[-1])])


def report(bonds: np.ndarray, intact: np.ndarray, brittleness: np.ndarray,
           alive: np.ndarray | None = None, hard_cutoff: float = 0.35) -> dict:
    """Fragments after a run and how the hard regions fared (rows of `bench control`)."""
    n = len(brittleness)
    labels = fragments(n, bonds, intact)
    counted = np.ones(n, bool) if alive is None else np.asarray(alive, bool)
    sizes = np.bincount(labels[counted])
    sizes = np.sort(sizes[sizes > 0])[::-1]
    regions = hard_regions(bonds, brittleness, hard_cutoff)
    hard = brittleness < hard_cutoff
    inside = hard[bonds[:, 0]] & hard[bonds[:, 1]]
    per_region = []
    for r in regions:
        member = np.zeros(n, bool)
        member[r] = True
        own = member[bonds[:, 0]] & member[bonds[:, 1]]
        home = np.bincount(labels[r]).argmax()          # the fragment holding most of it
        per_region.append({"elements": int(len(r)),
                           "broken_share": float((~intact[own]).mean()) if own.any() else 0.0,
                           "one_piece": bool(len(np.unique(labels[r])) == 1),
                           "attached": bool((labels == home).sum() >= ATTACHED_FACTOR * len(r))})
    return {"fragments": int(len(sizes)),
            "median_fragment_elements": weighted_median_size(sizes),
            "largest_fragments": sizes[:8].tolist(),
            "hard_broken_share": float((~intact[inside]).mean()) if inside.any() else 0.0,
            "hard_regions_intact": float(np.mean([r["one_piece"] for r in per_region]))
            if per_region else 1.0,
            "hard_regions_attached": float(np.mean([r["attached"] for r in per_region]))
            if per_region else 1.0,
            "hard_regions": per_region}


# ------------------------------------------------------------------------------ a scene's plan
class ControlPlan:
    """A scene's brittleness per element, bond levels and the resulting strength multipliers.
    `scale(...)` recomputes p for other parameters without rebuilding (the window's sliders)."""

    def __init__(self, config, brittleness, bonds, bond_levels, positions=None, spacing=None):
        self.config = config
        self.brittleness = brittleness            # (N,) or None when there is no map
        self.bonds = bonds
        self.bond_levels = bond_levels            # (B,) or None
        self.positions, self.spacing = positions, spacing
        self.bond_brittleness = None if brittleness is None else \
            0.5 * (brittleness[bonds[:, 0]] + brittleness[bonds[:, 1]])

    def set_levels(self, levels: int):
        """Rebuild the hierarchy with H = levels (numpy only: fast, nothing recompiles)."""
        import dataclasses
        self.config = dataclasses.replace(self.config, levels=int(levels))
        if self.brittleness is not None:
            self.bond_levels, _ = hierarchy_levels(self.positions, self.bonds, self.brittleness,
                                                   self.config.levels, self.spacing,
                                                   self.config.hard_cutoff)

    def scale(self, mode=None, p0=None, pH=None, exponent=None) -> np.ndarray | None:
        """p per bond for the config, or for the overrides given; None when p = 1."""
        c = self.config
        mode = mode or c.mode
        if mode == "none" or self.brittleness is None:
            return None
        return strength_scale(mode, self.bond_levels, self.bond_brittleness,
                              c.p0 if p0 is None else p0, c.pH if pH is None else pH,
                              c.exponent if exponent is None else exponent, c.levels)

    def report(self, intact, alive=None) -> dict:
        return report(self.bonds, np.asarray(intact, bool), self.brittleness, alive,
                      self.config.hard_cutoff)


def plan(config, mesh, packing, spacing: float) -> ControlPlan:
    """The scene's control: read and project its map (or the mesh colours), build the
    hierarchy. A mode other than 'none' without any map is a ConfigError."""
    b = None
    if config.map is not None:
        lo, hi = np.asarray(mesh.bounds[0]), np.asarray(mesh.bounds[1])
        b = project_map(load_map(config.map), packing.positions, packing.radii, config.map_axis,
                        lo, hi)
    else:
        b = mesh_brittleness(mesh, packing.positions)
    if b is None:
        if config.mode != "none":
            raise ConfigError(f"control mode {config.mode!r} needs a brittleness map: give "
                              "control.map (an image) or a mesh with vertex colours or a texture.")
        return ControlPlan(config, None, packing.bonds, None)
    levels, _ = hierarchy_levels(packing.positions, packing.bonds, b, config.levels, spacing,
                                 config.hard_cutoff)
    return ControlPlan(config, b, packing.bonds, levels, packing.positions, spacing)


def trial(world, control: ControlPlan, projectile, mode: str, duration: float) -> dict:
    """Reset `world` with the strengths of control `mode`, throw `projectile` at once, run
    `duration` seconds and report the fragments (the same World serves every mode and speed:
    only its limits change, nothing recompiles)."""
    world.set_strength_scale(control.scale(mode=mode))
    world.reset()
    world.throw(projectile)
    world.advance(duration)
    return control.report(world.state.bond_state.to_numpy() == 0)
