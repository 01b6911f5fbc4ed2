"""`render --export-usd shot.usdc` (or .usda): the shot as a USD stage, for Houdini, Blender,
Omniverse or usdview, written with usd-core (`pxr`).

    /Shot                        Xform, the default prim; metres (metersPerUnit 1), y up
      Pieces/piece_<i>           Xform per Voronoi piece: time-sampled xformOp:translate (the
        mesh                       element's centre, m) and xformOp:orient (quatf); hidden from
                                   the frame its element is crushed; its Mesh in the element's
                                   frame, faces coloured surface or crack (displayColor)
      Debris                     PointInstancer: per frame positions, orientationsf, scales and
        Prototypes/piece_<i>       protoIndices of the live debris, ids = pool slots; each
                                   prototype references its parent's piece mesh
      Projectiles/ball_<k>       Sphere per projectile slot: radius, time-sampled translate,
                                   invisible while the slot is empty
      Dust                       Points: the dust grid's cells above DUST_THRESHOLD kg/m^3 as
                                   points of the cell's width with a `density` primvar, at the
                                   frames the exporter sampled the grid

Frame f (from 0) is time code f + 1, at timeCodesPerSecond = framesPerSecond = the shot's fps:
time code k shows the state at k / fps seconds, as `time` in the npz export. A piece whose
pose never changes carries one value instead of samples.
"""
import numpy as np

DUST_THRESHOLD = 1e-3
"""kg/m^3: dust cells below this are not written (about 1/1000 of a thick cloud)."""


def write_usd(path: str, exporter):
    """Write the frames `exporter` (ti_render.export.Exporter) captured as a USD stage."""
    from pxr import Gf, Sdf, Usd, UsdGeom, Vt

    from ti_render.export import piece_meshes
    from ti_sim.cache import written_atomically
    shot, frames = exporter.shot, exporter.frames
    packing = shot.packing
    n_frames = len(frames["time"])
    codes = np.arange(1, n_frames + 1, dtype=np.float64)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageMetersPerUnit(stage, 1.0)
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.y)
    stage.SetTimeCodesPerSecond(shot.fps)
    stage.SetFramesPerSecond(shot.fps)
    stage.SetStartTimeCode(1.0)
    stage.SetEndTimeCode(float(n_frames))
    root = UsdGeom.Xform.Define(stage, "/Shot")
    stage.SetDefaultPrim(root.GetPrim())
    root.GetPrim().SetCustomDataByKey("scene", shot.scene.name)

    # ---------------------------------------------------------------- pieces
    crack = packing.piece_triangle_neighbor.astype(np.int64) >= 0   # interior faces
    positions = np.stack(frames["position"]).astype(np.float64)      # (F, N, 3)
    rotations = np.stack(frames["rotation"]).astype(np.float64)      # (F, N, 4) w, x, y, z
    moving = (np.ptp(positions, axis=0).max(1) > 0) | (np.ptp(rotations, axis=0).max(1) > 0)   # (N,)
    alive = np.stack(frames["alive"])                                 # (F, N)
    crushed = alive.min(0) == 0
    crushed_at = np.argmax(alive == 0, axis=0)                         # the first frame it is gone
    colors = Vt.Vec3fArray([Gf.Vec3f(*shot.scene.surface_color), Gf.Vec3f(*shot.scene.crack_color)])
    UsdGeom.Scope.Define(stage, "/Shot/Pieces")
    mesh_path, tracks = {}, []
    for i, points, local, rows in piece_meshes(packing):
        xform = UsdGeom.Xform.Define(stage, f"/Shot/Pieces/piece_{i}")
        translate, orient = xform.AddTranslateOp(), xform.AddOrientOp()
        if moving[i]:   # authored below, in one change block
            tracks.append((translate.GetAttr().GetPath(), orient.GetAttr().GetPath(), i))
        else:
            translate.Set(Gf.Vec3d(*positions[0, i]))
            orient.Set(Gf.Quatf(*rotations[0, i]))
        if crushed[i]:
            visibility = xform.CreateVisibilityAttr()
            visibility.Set(UsdGeom.Tokens.inherited, codes[0])
            visibility.Set(UsdGeom.Tokens.invisible, codes[crushed_at[i]])
        mesh = UsdGeom.Mesh.Define(stage, f"/Shot/Pieces/piece_{i}/mesh")
        mesh.CreatePointsAttr(Vt.Vec3fArray.FromNumpy(points))
        mesh.CreateExtentAttr(Vt.Vec3fArray.FromNumpy(np.stack([points.min(0), points.max(0)])))
        mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(rows), 3, np.int32)))
        mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(local.reshape(-1).astype(np.int32)))
        mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
        color = mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.uniform)
        color.Set(colors)
        color.SetIndices(Vt.IntArray.FromNumpy(crack[rows].astype(np.int32)))
        mesh_path[i] = mesh.GetPath()
    layer = stage.GetRootLayer()
    with Sdf.ChangeBlock():   # time samples straight into the layer: many times faster than Set
        for translate_path, orient_path, i in tracks:
            for k, code in enumerate(codes):
                layer.SetTimeSample(translate_path, code, Gf.Vec3d(*positions[k, i]))
                layer.SetTimeSample(orient_path, code, Gf.Quatf(*rotations[k, i]))

    # ---------------------------------------------------------------- debris
    offsets = np.asarray(exporter.debris_offset, np.int64)
    if offsets[-1] > 0:
        debris = {key: np.concatenate(parts) for key, parts in exporter.debris.items()}
        instancer = UsdGeom.PointInstancer.Define(stage, "/Shot/Debris")
        UsdGeom.Scope.Define(stage, "/Shot/Debris/Prototypes")
        parents = np.unique(debris["parent"])
        targets = []
        for e in parents:
            proto = UsdGeom.Xform.Define(stage, f"/Shot/Debris/Prototypes/piece_{e}")
            child = stage.DefinePrim(proto.GetPath().AppendChild("mesh"))
            child.GetReferences().AddInternalReference(mesh_path[int(e)])
            targets.append(proto.GetPath())
        instancer.CreatePrototypesRel().SetTargets(targets)
        proto_of = np.searchsorted(parents, debris["parent"]).astype(np.int32)
        piece_size = np.cbrt(packing.volumes).astype(np.float32)
        scale = (debris["size"] / piece_size[debris["parent"]]).astype(np.float32)
        attrs = (instancer.CreatePositionsAttr(), instancer.CreateOrientationsfAttr(),
                 instancer.CreateScalesAttr(), instancer.CreateProtoIndicesAttr(), instancer.CreateIdsAttr())
        for k, code in enumerate(codes):
            rows = slice(offsets[k], offsets[k + 1])
            attrs[0].Set(Vt.Vec3fArray.FromNumpy(debris["position"][rows].astype(np.float32)), code)
            attrs[1].Set(Vt.QuatfArray.FromNumpy(debris["rotation"][rows][:, [1, 2, 3, 0]].astype(np.float32)), code)
            attrs[2].Set(Vt.Vec3fArray.FromNumpy(np.repeat(scale[rows, None], 3, 1)), code)
            attrs[3].Set(Vt.IntArray.FromNumpy(proto_of[rows]), code)
            attrs[4].Set(Vt.Int64Array.FromNumpy(debris["id"][rows].astype(np.int64)), code)

    # ---------------------------------------------------------------- projectiles
    proj_x, proj_radius = np.stack(frames["proj_x"]), np.stack(frames["proj_radius"])
    thrown = np.flatnonzero(proj_radius.max(0) > 0)
    if len(thrown):
        UsdGeom.Scope.Define(stage, "/Shot/Projectiles")
    for p in thrown:
        ball = UsdGeom.Sphere.Define(stage, f"/Shot/Projectiles/ball_{p}")
        ball.CreateRadiusAttr(float(proj_radius[proj_radius[:, p] > 0, p][0]))
        translate, visibility = ball.AddTranslateOp(), ball.CreateVisibilityAttr()
        for k, code in enumerate(codes):
            translate.Set(Gf.Vec3d(*proj_x[k, p].astype(np.float64)), code)
            visibility.Set(UsdGeom.Tokens.inherited if proj_radius[k, p] > 0 else UsdGeom.Tokens.invisible, code)

    # ---------------------------------------------------------------- dust
    dust = shot.world.dust
    if dust is not None and exporter.dust_frame:
        points = UsdGeom.Points.Define(stage, "/Shot/Dust")
        density_var = UsdGeom.PrimvarsAPI(points).CreatePrimvar("density", Sdf.ValueTypeNames.FloatArray,
                                                                UsdGeom.Tokens.vertex)
        lower, h = np.asarray(dust.lower, np.float64), float(dust.h)
        points_attr, widths_attr = points.CreatePointsAttr(), points.CreateWidthsAttr()
        for frame, density in zip(exporter.dust_frame, exporter.dust_density):
            cells = np.argwhere(density > DUST_THRESHOLD)
            centres = (lower + (cells + 0.5) * h).astype(np.float32)
            code = codes[frame]
            points_attr.Set(Vt.Vec3fArray.FromNumpy(centres), code)
            widths_attr.Set(Vt.FloatArray.FromNumpy(np.full(len(cells), h, np.float32)), code)
            density_var.Set(Vt.FloatArray.FromNumpy(density[tuple(cells.T)].astype(np.float32)), code)
    with written_atomically(path) as temp:   # the format follows the extension, .usdc or .usda
        if not stage.GetRootLayer().Export(temp):
            raise OSError(f"USD could not write {path}")
