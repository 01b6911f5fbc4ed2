"""A simulated shot out of the program, for lighting and rendering elsewhere.

`render --export shot.npz` (numpy, float32, SI units):
  time (F,)                      simulated time at the end of each frame, s
  element_rest (N, 3)            element centres at rest, m
  element_position (F, N, 3)     centres per frame, m
  element_rotation (F, N, 4)     orientations per frame, unit quaternions (w, x, y, z)
  element_alive (F, N)           0 once crushed into debris and dust
  bond_pair (B, 2)               the elements each bond joins
  break_bond, break_time, break_mode (K,)   the break log: bond index, s, mode name
  debris_offset (F + 1,)         frame f's debris are rows debris_offset[f]:debris_offset[f+1] of
  debris_position (D, 3), debris_rotation (D, 4), debris_size (D,), debris_parent (D,),
  debris_id (D,)                 the piece's slot in the debris pool (stable over its life)
  projectile_position (F, P, 3), projectile_radius (F, P)   each ball slot, m (radius 0: empty)
  dust_frame (G,), dust_density (G, nx, ny, nz)   the dust grid every DUST_EVERY frames, kg/m^3
  dust_lower (3,), dust_cell (1,)                 grid origin and cell size, m

`render --export-usd shot.usdc` (or .usda) writes the same shot as a USD stage: see ti_render/usd.py.

`render --export-glb folder/` writes folder/<scene>.glb: one node per Voronoi piece (its mesh
in the element's frame, y up, metres) with a translation and rotation track over the shot's
frames, so Blender (File > Import > glTF) or any glTF viewer plays the fracture back.
"""
import json
import os
import struct

import numpy as np

from ti_sim.cache import written_atomically
from ti_sim.fields import read_fields

DEBRIS_FIELDS = ("state", "x", "q", "size", "parent")
"""The debris pool's fields a frame records (one read)."""
DEBRIS_FIELD_OF = {"position": "x", "rotation": "q"}

DUST_EVERY = 10


def piece_meshes(packing):
    """Each Voronoi piece's own mesh, in its element's frame: yields (element, points (V, 3)
    float32 relative to the element's rest centre, triangles (T, 3) into those points, and the
    rows of packing.piece_triangles they are); pieces without triangles are skipped."""
    rest = packing.positions.astype(np.float32)
    verts = packing.piece_vertices.astype(np.float32)
    tris = packing.piece_triangles.astype(np.int64)
    tri_owner = packing.piece_vertex_element.astype(np.int64)[tris[:, 0]]
    order = np.argsort(tri_owner, kind="stable")
    starts = np.searchsorted(tri_owner[order], np.arange(len(rest) + 1))
    for i in range(len(rest)):
        rows = order[starts[i]:starts[i + 1]]
        if len(rows):
            used, local = np.unique(tris[rows], return_inverse=True)
            yield i, verts[used] - rest[i], local.reshape(-1, 3), rows


class Exporter:
    def __init__(self, shot, npz_path=None, glb_dir=None, usd_path=None, dust_every=DUST_EVERY):
        self.shot, self.npz_path, self.glb_dir, self.usd_path = shot, npz_path, glb_dir, usd_path
        self.dust_every = int(dust_every)
        self.frames = {"time": [], "position": [], "rotation": [], "alive": [], "proj_x": [], "proj_radius": []}
        self.debris = {"position": [], "rotation": [], "size": [], "parent": [], "id": []}
        self.debris_offset = [0]
        self.dust_frame, self.dust_density = [], []

    def capture(self):
        """Record the current frame: displacements, orientations, alive flags, live debris and
        (every dust_every frames) the dust density, in one read of the state and one of the pool."""
        w = self.shot.world
        now = read_fields(w.state, names=("u", "q", "alive", "proj_x", "proj_radius"))
        self.frames["time"].append(w.time)
        self.frames["position"].append((w.model.host["rest_position"] + now["u"]).astype(np.float32))
        self.frames["rotation"].append(now["q"])
        self.frames["alive"].append(now["alive"].astype(np.int8))
        self.frames["proj_x"].append(now["proj_x"])
        self.frames["proj_radius"].append(now["proj_radius"])   # 0: an empty slot
        pool = getattr(w, "debris", None) if w.crushing else None
        if pool is not None:
            n = min(int(pool.count[None]), pool.x.shape[0])
            live = read_fields(pool, dict.fromkeys(DEBRIS_FIELDS, n), names=DEBRIS_FIELDS)
            keep = live["state"] != 0
            for key in ("position", "rotation", "size", "parent"):
                self.debris[key].append(live[DEBRIS_FIELD_OF.get(key, key)][keep])
            self.debris["id"].append(np.flatnonzero(keep).astype(np.int32))   # pool slot
            self.debris_offset.append(self.debris_offset[-1] + int(keep.sum()))
        else:
            self.debris_offset.append(self.debris_offset[-1])
        frame = len(self.frames["time"]) - 1
        if w.dust is not None and frame % self.dust_every == 0:
            self.dust_frame.append(frame)
            self.dust_density.append(w.dust.density.to_numpy())

    def close(self):
        if not self.frames["time"]:
            return  # nothing was captured (the run stopped in its first frame)
        if self.npz_path:
            self.write_npz(self.npz_path)
        if self.glb_dir:
            os.makedirs(self.glb_dir, exist_ok=True)
            self.write_glb(os.path.join(self.glb_dir, f"{self.shot.scene.name}.glb"))
        if self.usd_path:
            from ti_render.usd import write_usd
            write_usd(self.usd_path, self)

    # ------------------------------------------------------------------ npz
    def write_npz(self, path):
        w, f = self.shot.world, self.frames
        log = w.break_log()
        out = {"time": np.asarray(f["time"], np.float32),
               "element_rest": w.model.host["rest_position"],
               "element_position": np.stack(f["position"]),
               "element_rotation": np.stack(f["rotation"]),
               "element_alive": np.stack(f["alive"]),
               "projectile_position": np.stack(f["proj_x"]), "projectile_radius": np.stack(f["proj_radius"]),
               "bond_pair": w.model.host["bond_pair"],
               "break_bond": log["bond"], "break_time": log["time"],
               "break_mode": np.asarray(log["mode"], dtype="U8"),
               "break_count": np.int64(log["count"]),   # more than logged when the log filled
               "debris_offset": np.asarray(self.debris_offset, np.int64)}
        for key, parts in self.debris.items():
            width = {"position": (3,), "rotation": (4,)}.get(key, ())
            dtype = np.int32 if key in ("parent", "id") else np.float32
            out[f"debris_{key}"] = np.concatenate(parts) if parts else np.zeros((0,) + width, dtype)
        if w.dust is not None:
            out["dust_frame"] = np.asarray(self.dust_frame, np.int32)
            out["dust_density"] = np.stack(self.dust_density) if self.dust_density else \
                np.zeros((0,) + tuple(w.dust.dims), np.float32)
            out["dust_lower"] = np.asarray(w.dust.lower, np.float32)
            out["dust_cell"] = np.asarray([w.dust.h], np.float32)
        with written_atomically(path) as temp:
            np.savez_compressed(temp, **out)

    # ------------------------------------------------------------------ glb
    def write_glb(self, path):
        """glTF 2.0 binary: a node and a mesh per piece, one translation and one rotation
        channel per node (linear; glTF quaternions are x, y, z, w)."""
        times = np.asarray(self.frames["time"], np.float32)
        positions = np.stack(self.frames["position"])            # (F, N, 3)
        rotations = np.stack(self.frames["rotation"])[..., [1, 2, 3, 0]]   # (F, N, 4) xyzw
        blob = bytearray()
        views, accessors = [], []

        def add(array, component, kind, target=None, bounds=False):
            array = np.ascontiguousarray(array)
            while len(blob) % 4:
                blob.append(0)
            view = {"buffer": 0, "byteOffset": len(blob), "byteLength": array.nbytes}
            if target:
                view["target"] = target
            blob.extend(array.tobytes())
            views.append(view)
            acc = {"bufferView": len(views) - 1, "componentType": component,
                   "count": int(array.shape[0]), "type": kind}
            if bounds:
                acc["min"] = array.min(0).tolist() if array.ndim > 1 else [float(array.min())]
                acc["max"] = array.max(0).tolist() if array.ndim > 1 else [float(array.max())]
            accessors.append(acc)
            return len(accessors) - 1

        FLOAT, UINT = 5126, 5125
        meshes, nodes, samplers, channels = [], [], [], []
        time_acc = add(times, FLOAT, "SCALAR", bounds=True)
        for i, pos, local, _ in piece_meshes(self.shot.packing):
            p_acc = add(pos, FLOAT, "VEC3", target=34962, bounds=True)
            i_acc = add(local.astype(np.uint32).reshape(-1), UINT, "SCALAR", target=34963)
            meshes.append({"primitives": [{"attributes": {"POSITION": p_acc}, "indices": i_acc}]})
            node = len(nodes)
            nodes.append({"name": f"piece_{i}", "mesh": len(meshes) - 1,
                          "translation": positions[0, i].tolist(), "rotation": rotations[0, i].tolist()})
            for path_name, values, kind in (("translation", positions[:, i], "VEC3"),
                                            ("rotation", rotations[:, i], "VEC4")):
                out_acc = add(values.astype(np.float32), FLOAT, kind)
                samplers.append({"input": time_acc, "output": out_acc, "interpolation": "LINEAR"})
                channels.append({"sampler": len(samplers) - 1, "target": {"node": node, "path": path_name}})
        while len(blob) % 4:
            blob.append(0)
        doc = {"asset": {"version": "2.0", "generator": "ti-destruction"},
               "scene": 0, "scenes": [{"nodes": list(range(len(nodes)))}], "nodes": nodes,
               "meshes": meshes, "accessors": accessors, "bufferViews": views,
               "buffers": [{"byteLength": len(blob)}],
               "animations": [{"name": self.shot.scene.name, "samplers": samplers, "channels": channels}]}
        text = json.dumps(doc, separators=(",", ":")).encode()
        text += b" " * (-len(text) % 4)
        with written_atomically(path) as temp, open(temp, "wb") as f:
            f.write(struct.pack("<4sII", b"glTF", 2, 12 + 8 + len(text) + 8 + len(blob)))
            f.write(struct.pack("<I4s", len(text), b"JSON"))
            f.write(text)
            f.write(struct.pack("<I4s", len(blob), b"BIN\x00"))
            f.write(bytes(blob))
