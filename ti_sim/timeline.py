"""A timeline of a Simulation: its last frames kept as snapshots, to scrub back to and resume
from, in memory within a budget (the window) or on disk (`render --cache`, `run --replay`).

A frame is `Simulation.snapshot()` after the frame's step (frame 0: before the first step):
the elements, bonds, projectiles, neighbour lists, debris, dust and break log. Restoring frame
k and stepping on gives the frames of the run it was recorded from, bit for bit.

The disk cache is an npz (a zip of .npy members) written as the frames come, so neither the
render nor the replay holds more than one frame: `meta.json` (the scene, seed, fps and frame
count), then `f<k>/<key>.npy` for each frame k, the keys being the snapshot's nested names
joined by dots.
"""
import collections
import json
import zipfile

import numpy as np

DEFAULT_BUDGET_MB = 2048
"""Memory the window's timeline may hold (the wall after its impact: 6.2 MB a frame, 332 frames,
11 s at 30 fps)."""
CACHE_VERSION = 4
"""2: the state holds proj_in_use (the projectile loops' bound); 3: the contacts' rolling springs
(contact_turn, ground_turn, proj_turn); 4: the contact histories packed, only the slots the next
substep reads (state.CONTACT_FIELDS)."""
SCALAR = "#"


def snapshot_bytes(snapshot) -> int:
    """Bytes a snapshot holds in memory (its arrays; 8 for each host scalar)."""
    if isinstance(snapshot, dict):
        return sum(snapshot_bytes(v) for v in snapshot.values())
    return snapshot.nbytes if isinstance(snapshot, np.ndarray) else 8


def flatten(snapshot: dict, prefix: str = "") -> dict:
    """{"world.state.u": array, ...}; a host scalar (a clock, a count, a flag; None is NaN)
    becomes a 0-d array whose key ends in SCALAR."""
    out = {}
    for key, value in snapshot.items():
        if isinstance(value, dict):
            out.update(flatten(value, f"{prefix}{key}."))
        elif isinstance(value, np.ndarray):
            out[prefix + key] = value
        else:
            out[prefix + key + SCALAR] = np.asarray(np.nan if value is None else value)
    return out


def unflatten(arrays: dict) -> dict:
    """The nested snapshot back from `flatten`."""
    out = {}
    for key, value in arrays.items():
        if key.endswith(SCALAR):
            key, value = key[:-len(SCALAR)], value.item()
            value = None if isinstance(value, float) and value != value else value
        *path, leaf = key.split(".")
        node = out
        for part in path:
            node = node.setdefault(part, {})
        node[leaf] = value
    return out


class Timeline:
    """Frames of one Simulation in memory, oldest dropped first past `budget_mb`."""

    def __init__(self, budget_mb: float = DEFAULT_BUDGET_MB):
        self.budget_bytes = int(budget_mb * 2 ** 20)
        self.frames = collections.OrderedDict()   # frame index -> snapshot, ascending
        self.nbytes = 0

    def __len__(self):
        return len(self.frames)

    @property
    def first(self):
        return next(iter(self.frames)) if self.frames else None

    @property
    def last(self):
        return next(reversed(self.frames)) if self.frames else None

    @property
    def frame_bytes(self) -> float:
        """Mean bytes per frame held (0 when empty)."""
        return self.nbytes / len(self.frames) if self.frames else 0.0

    @property
    def capacity(self) -> int:
        """Frames the budget holds at the current mean frame size."""
        return int(self.budget_bytes // self.frame_bytes) if self.frames else 0

    @property
    def seconds(self) -> float:
        """Simulated seconds from the first frame held to the last."""
        if len(self.frames) < 2:
            return 0.0
        return self.frames[self.last]["world"]["state"]["time"] - self.frames[self.first]["world"]["state"]["time"]

    @property
    def capacity_seconds(self) -> float:
        """Simulated seconds the budget holds at the current seconds and bytes per frame."""
        return self.seconds / (len(self.frames) - 1) * self.capacity if len(self.frames) > 1 else 0.0

    def record(self, index: int, snapshot: dict):
        """Keep `snapshot` as frame `index`; frames after it (a future that was left by
        scrubbing back and resuming) are dropped, then the oldest ones past the budget."""
        self.drop_after(index - 1)
        self.frames[index] = snapshot
        self.nbytes += snapshot_bytes(snapshot)
        while len(self.frames) > 1 and self.nbytes > self.budget_bytes:
            _, old = self.frames.popitem(last=False)
            self.nbytes -= snapshot_bytes(old)

    def drop_after(self, index: int):
        while self.frames and self.last > index:
            _, old = self.frames.popitem()
            self.nbytes -= snapshot_bytes(old)

    def get(self, index: int) -> dict:
        return self.frames[index]


class CacheWriter:
    """Streams frames into the disk cache at `path` (use ti_sim.cache.written_atomically's
    temporary path); `close` writes meta.json with the frame count."""

    def __init__(self, path: str, meta: dict):
        self.zip = zipfile.ZipFile(path, "w", compression=zipfile.ZIP_DEFLATED, compresslevel=1)
        self.meta, self.indices = dict(meta, version=CACHE_VERSION), []

    def add(self, index: int, snapshot: dict):
        for key, array in flatten(snapshot).items():
            with self.zip.open(f"f{index}/{key}.npy", "w", force_zip64=True) as member:
                np.lib.format.write_array(member, array, allow_pickle=False)
        self.indices.append(index)

    def close(self):
        self.zip.writestr("meta.json", json.dumps(dict(self.meta, frames=self.indices)))
        self.zip.close()


class CacheReader:
    """A disk cache opened for replay: `meta` (scene spec, seed, fps, frames) and `get(k)`,
    read from the file when asked for. Raises ValueError when `path` is not such a cache."""

    def __init__(self, path: str):
        try:
            self.zip = zipfile.ZipFile(path)
            self.meta = json.loads(self.zip.read("meta.json"))
        except (OSError, KeyError, ValueError, zipfile.BadZipFile):
            raise ValueError(f"{path!r} is not a cache written by `render --cache`") from None
        if self.meta.get("version") != CACHE_VERSION:
            raise ValueError(f"{path!r} is a cache of another version ({self.meta.get('version')}); "
                             f"render it again with this one")
        self.indices = list(self.meta["frames"])
        self.members = collections.defaultdict(list)
        for name in self.zip.namelist():
            if name.startswith("f") and name.endswith(".npy"):
                frame, key = name[1:-4].split("/", 1)
                self.members[int(frame)].append(key)

    def __len__(self):
        return len(self.indices)

    @property
    def first(self):
        return self.indices[0] if self.indices else None

    @property
    def last(self):
        return self.indices[-1] if self.indices else None

    def get(self, index: int) -> dict:
        arrays = {}
        for key in self.members[index]:
            with self.zip.open(f"f{index}/{key}.npy") as member:
                arrays[key] = np.lib.format.read_array(member, allow_pickle=False)
        return unflatten(arrays)
