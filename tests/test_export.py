"""The export of a shot (ti_render/export.py, ti_render/usd.py) read back: the npz against the
run's own state, the glb's structure and animation and the USD stage against the npz."""
import json
import struct

import numpy as np
import pytest


def read_glb(path):
    with open(path, "rb") as f:
        data = f.read()
    magic, version, length = struct.unpack_from("<4sII", data, 0)
    assert magic == b"glTF" and version == 2 and length == len(data)
    json_len, json_kind = struct.unpack_from("<I4s", data, 12)
    assert json_kind == b"JSON"
    doc = json.loads(data[20:20 + json_len])
    bin_len, bin_kind = struct.unpack_from("<I4s", data, 20 + json_len)
    assert bin_kind == b"BIN\x00"
    blob = data[28 + json_len:28 + json_len + bin_len]
    return doc, blob


def accessor(doc, blob, index):
    acc = doc["accessors"][index]
    view = doc["bufferViews"][acc["bufferView"]]
    width = {"SCALAR": 1, "VEC3": 3, "VEC4": 4}[acc["type"]]
    dtype = {5126: np.float32, 5125: np.uint32}[acc["componentType"]]
    raw = np.frombuffer(blob, dtype, acc["count"] * width, view["byteOffset"])
    return raw.reshape(acc["count"], width) if width > 1 else raw


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    """The pillar (debris and dust on) for 4 frames, captured every frame."""
    import taichi as ti

    from scenes import get_scene
    from ti_render.export import Exporter
    from app.backend import init_taichi
    from app.shot import Shot
    init_taichi("cpu", log_level=ti.WARN)
    tmp_path = tmp_path_factory.mktemp("export")
    shot = Shot(get_scene("pillar"), res=(96, 64))
    exporter = Exporter(shot, str(tmp_path / "shot.npz"), str(tmp_path / "glb"), str(tmp_path / "shot.usda"),
                        dust_every=2)
    for _ in range(4):
        shot.frame()
        exporter.capture()
    exporter.close()
    yield shot, np.load(tmp_path / "shot.npz"), read_glb(tmp_path / "glb" / "pillar.glb"), tmp_path / "shot.usda"
    ti.reset()


def test_npz_holds_the_run(exported):
    shot, npz, _, _ = exported
    state = shot.world.read_state()
    n, frames = shot.world.n_elements, 4
    assert npz["element_position"].shape == (frames, n, 3)
    assert np.array_equal(npz["element_position"][-1], state["x"].astype(np.float32))
    assert np.array_equal(npz["element_rotation"][-1], state["q"].astype(np.float32))
    assert npz["time"][-1] == pytest.approx(shot.world.time)
    log = shot.world.break_log()
    assert np.array_equal(npz["break_bond"], log["bond"]) and len(npz["break_mode"]) == len(log["bond"])
    assert npz["debris_offset"].shape == (frames + 1,)
    assert npz["debris_offset"][-1] == len(npz["debris_position"])
    assert list(npz["dust_frame"]) == [0, 2]
    assert npz["dust_density"].shape == (2,) + tuple(shot.world.dust.dims)
    assert np.array_equal(npz["dust_density"][-1] >= 0, np.ones_like(npz["dust_density"][-1], bool))


def test_glb_pieces_follow_their_elements(exported):
    shot, npz, (doc, blob), _ = exported
    packing = shot.packing
    nodes = doc["nodes"]
    assert len(nodes) == packing.n_elements
    assert len(doc["animations"][0]["channels"]) == 2 * len(nodes)
    times = accessor(doc, blob, doc["animations"][0]["samplers"][0]["input"])
    assert np.allclose(times, npz["time"])
    # every node's tracks are the npz poses (glTF quaternions are x, y, z, w)
    for channel in doc["animations"][0]["channels"][:200]:
        node = channel["target"]["node"]
        element = int(nodes[node]["name"].split("_")[1])
        values = accessor(doc, blob, doc["animations"][0]["samplers"][channel["sampler"]]["output"])
        if channel["target"]["path"] == "translation":
            assert np.array_equal(values, npz["element_position"][:, element])
        else:
            assert np.array_equal(values, npz["element_rotation"][:, element][:, [1, 2, 3, 0]])
    # a piece's mesh placed by its rest pose is the piece where the packing cut it
    mesh = doc["meshes"][nodes[0]["mesh"]]["primitives"][0]
    local = accessor(doc, blob, mesh["attributes"]["POSITION"])
    element = int(nodes[0]["name"].split("_")[1])
    mine = packing.piece_vertices[packing.piece_vertex_element == element]
    placed = local + packing.positions[element]
    assert all(np.min(np.linalg.norm(mine - p, axis=1)) < 1e-5 for p in placed)


def test_usd_stage_holds_the_shot_as_the_npz_does(exported):
    """Read back with pxr: one Xform and Mesh per Voronoi piece, a debris PointInstancer, the
    ball and the dust points; metres, y up, the shot's frame rate and frames 1..F as time
    codes; a piece's translate and orient at a frame are the npz pose of that frame, and the
    debris instances of a frame are the npz debris of that frame."""
    from pxr import Usd, UsdGeom
    shot, npz, _, path = exported
    stage = Usd.Stage.Open(str(path))
    frames = len(npz["time"])
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (1.0, float(frames))
    assert stage.GetTimeCodesPerSecond() == stage.GetFramesPerSecond() == shot.fps
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y and UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    pieces = stage.GetPrimAtPath("/Shot/Pieces").GetChildren()
    with_faces = np.unique(shot.packing.piece_vertex_element[shot.packing.piece_triangles[:, 0]])
    assert len(pieces) == len(with_faces) == shot.packing.n_elements
    assert all(p.GetChild("mesh").IsA(UsdGeom.Mesh) for p in pieces)
    moved = int(np.argmax(np.linalg.norm(npz["element_position"][-1] - npz["element_position"][0], axis=1)))
    xform = UsdGeom.Xformable(stage.GetPrimAtPath(f"/Shot/Pieces/piece_{moved}"))
    for frame in (0, frames - 1):
        translate, orient = (op.Get(frame + 1) for op in xform.GetOrderedXformOps())
        assert np.allclose(translate, npz["element_position"][frame, moved], atol=1e-6)
        w, xyz = orient.GetReal(), orient.GetImaginary()
        assert np.allclose([w, *xyz], npz["element_rotation"][frame, moved], atol=1e-6)
    instancer = UsdGeom.PointInstancer(stage.GetPrimAtPath("/Shot/Debris"))
    parents = np.unique(npz["debris_parent"])
    assert len(instancer.GetPrototypesRel().GetTargets()) == len(parents) > 0
    rows = slice(npz["debris_offset"][-2], npz["debris_offset"][-1])
    positions = np.asarray(instancer.GetPositionsAttr().Get(frames))
    assert np.array_equal(positions, npz["debris_position"][rows])
    indices = np.asarray(instancer.GetProtoIndicesAttr().Get(frames))
    assert np.array_equal(parents[indices], npz["debris_parent"][rows])
    ball = stage.GetPrimAtPath("/Shot/Projectiles/ball_0")
    assert ball.IsA(UsdGeom.Sphere)
    assert np.allclose(UsdGeom.Xformable(ball).GetOrderedXformOps()[0].Get(frames),
                       npz["projectile_position"][-1, 0], atol=1e-6)
    dust = UsdGeom.Points(stage.GetPrimAtPath("/Shot/Dust"))
    assert dust.GetPointsAttr().GetTimeSamples() == [f + 1.0 for f in npz["dust_frame"]]


def test_scrubbing_back_and_resuming_repeats_the_run_bit_for_bit(exported, tmp_path):
    """The pillar (debris and dust on) recorded frame by frame into a Timeline; going back to
    a recorded frame (Shot.show) and simulating on gives the straight run's state, every
    field of the elements, bonds, neighbour lists, debris, dust and clocks bit for bit, and
    the same picture. The disk cache (render --cache, run --replay) holds the same frames,
    and a timeline over its budget keeps the newest ones."""
    from ti_sim.timeline import CacheReader, CacheWriter, Timeline, flatten, snapshot_bytes
    shot = exported[0]
    back_to = (shot.frame_index, shot.snapshot())   # the other tests read the fixture's state
    timeline = Timeline()
    timeline.record(shot.frame_index, shot.snapshot())
    for _ in range(4):
        shot.step()
        timeline.record(shot.frame_index, shot.snapshot())
    assert timeline.seconds == pytest.approx(4 / shot.fps) and timeline.capacity > 100
    shot.draw()
    straight_image = shot.raster.to_numpy_rgb8()
    straight = flatten(timeline.get(timeline.last))
    assert straight["world.debris.x"].shape[0] > 0 and shot.world.dust.has_dust()

    k = timeline.first + 1
    shot.show(k, timeline.get(k))
    assert shot.frame_index == k and shot.last_substeps == 0
    timeline.drop_after(k)
    assert timeline.last == k
    while shot.frame_index < back_to[0] + 4:
        shot.step()
        timeline.record(shot.frame_index, shot.snapshot())
    resumed = flatten(timeline.get(timeline.last))
    assert resumed.keys() == straight.keys()
    differ = [key for key in straight if straight[key].tobytes() != resumed[key].tobytes()]
    assert not differ, f"resumed run differs from the straight run in {differ}"
    shot.draw()
    assert np.array_equal(shot.raster.to_numpy_rgb8(), straight_image)

    path = tmp_path / "cache.npz"
    writer = CacheWriter(str(path), {"scene_options": {}, "seed": 0, "fps": shot.fps})
    for index in timeline.frames:
        writer.add(index, timeline.get(index))
    writer.close()
    reader = CacheReader(str(path))
    assert reader.indices == list(timeline.frames)
    for index in (reader.first, reader.last):
        on_disk, in_memory = flatten(reader.get(index)), flatten(timeline.get(index))
        assert on_disk.keys() == in_memory.keys()
        assert all(on_disk[key].tobytes() == in_memory[key].tobytes() for key in on_disk)

    frame_mb = snapshot_bytes(timeline.get(timeline.last)) / 2 ** 20
    small = Timeline(budget_mb=2.5 * frame_mb)
    for index in timeline.frames:
        small.record(index, timeline.get(index))
    assert list(small.frames) == list(timeline.frames)[-2:] and small.nbytes <= small.budget_bytes
    shot.show(*back_to)
