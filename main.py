"""Command line of the destruction simulator: run (window), render (video), scenes, bench.

Taichi starts (app.backend.init_taichi) once the input is checked. Bad input ends with one
sentence on stderr and exit code 2, before any heavy work starts; a simulation that diverges
(SimulationError) ends with one sentence and exit code 3, keeping the frames and --stats
written up to it.
"""
import argparse
import contextlib
import dataclasses
import json
import os
import sys
import time

os.environ.setdefault("TI_LOG_LEVEL", "error")  # before taichi is imported: no banner on stdout

from app import backend
from app.backend import ARCHS, BackendError, default_arch, init_taichi
from bench import SUITES
from ti_render.output import FrameWriter, OutputError, check_image_path, check_writable
from ti_sim.cache import written_atomically
from ti_sim.config import CONTROL_MODES, ConfigError, SimulationError, replace

try:
    from scenes import DEFAULT_SCENE, SCENES, get_scene
except ConfigError as err:  # a broken scenes/*.toml is read at import: one sentence, not a traceback
    print(f"error: {err}", file=sys.stderr)
    sys.exit(2)

CAMERA_PRESETS = ("home", "front", "back", "side", "top")
FALLBACK_FRAMES = 90
"""Frames rendered to out/<scene>.mp4 when `run` finds no display (3 s at 30 fps)."""
MAX_RES = 7680


class UsageError(Exception):
    """Bad command-line input; the message is one sentence."""


def fail(message: str) -> None:
    print(f"error: {message}", file=sys.stderr)
    sys.exit(2)


def note(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


class Parser(argparse.ArgumentParser):
    def error(self, message):
        # argparse says "argument --frames: must be ..."; keep it one sentence
        fail(message[:1].upper() + message[1:].rstrip(".") + f" (see `python {self.prog} --help`).")


def parse_res(text: str):
    try:
        w, h = (int(part) for part in text.lower().split("x"))
    except ValueError:
        raise UsageError(f"--res {text!r} is not WIDTHxHEIGHT; use e.g. 640x360.") from None
    if not (16 <= w <= MAX_RES and 16 <= h <= MAX_RES):
        raise UsageError(f"--res {text!r} is out of range; width and height must be between 16 and {MAX_RES}.")
    return w, h


def positive_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}") from None
    if value <= 0:
        raise argparse.ArgumentTypeError(f"must be a positive integer, got {text!r}")
    return value


def non_negative_int(text):
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"must be a non-negative integer, got {text!r}")
    return value


def scene_config(shot) -> dict:
    """The run's resolved configuration, as --stats records it."""
    s, w = shot.scene, shot.world
    return {"scene": s.name, "spacing": s.spacing, "material": dataclasses.asdict(s.material),
            "solver": dataclasses.asdict(s.solver),
            "projectiles": [dataclasses.asdict(p) for p in s.projectiles],
            "elements": w.n_elements, "bonds": w.n_bonds, "dt": shot.world.substeps_for(1.0 / shot.fps)[1],
            "dt_stable_limit": w.dt_limit, "total_mass": w.total_mass,
            "render_triangles": shot.fragments.n_triangles}


# ---------------------------------------------------------------------------- commands
def cmd_scenes(args):
    width = max(len(name) for name in SCENES)
    for i, (name, scene) in enumerate(SCENES.items(), 1):
        default = " (default)" if name == DEFAULT_SCENE else ""
        print(f"{i}  {name:<{width}}  {scene.summary}{default}")
    return 0


def render_video(scene, res, frames, fps, out, stats_path, seed, arch, look, export=None, cache=None,
                 replay=None):
    """Render `frames` frames of `scene` to `out`. cache: (path, meta) to write the shot's
    timeline to (ti_sim/timeline.py); replay: a CacheReader whose frames are drawn instead of
    simulated."""
    from tqdm import tqdm
    from app.shot import Shot
    from ti_sim.timeline import CacheWriter
    started = time.perf_counter()
    shot = Shot(scene, res=res, seed=seed, fps=fps, **look)
    announce_backend()
    writer = FrameWriter(out, fps)
    exporter = None
    if export and any(export.values()):
        from ti_render.export import Exporter
        exporter = Exporter(shot, export.get("npz"), export.get("glb"), export.get("usd"))
    records, failure = [], None
    with contextlib.ExitStack() as stack:
        timeline = None
        if cache is not None:
            timeline = CacheWriter(stack.enter_context(written_atomically(cache[0])), cache[1])
            stack.callback(timeline.close)   # kept up to a failure, like the video
            timeline.add(0, shot.snapshot())
        try:
            for k in tqdm(range(frames), desc=f"{scene.name} -> {out}", unit="frame", file=sys.stderr):
                start = time.perf_counter()
                if replay is not None:   # frame k + 1 of the cache: its first is the initial state
                    index = replay.indices[k + 1]
                    shot.show(index, replay.get(index))
                    shot.draw()
                else:
                    shot.frame()
                picture = shot.display_image()
                if timeline is not None:
                    kept = time.perf_counter()
                    timeline.add(shot.frame_index, shot.snapshot())
                    shot.ms["timeline"] = 1e3 * (time.perf_counter() - kept)
                frame_ms = 1e3 * (time.perf_counter() - start)  # the time the stages share out
                records.append(dict(shot.record(), frame_ms=round(frame_ms, 3)))
                writer.append(picture)
                if exporter is not None:
                    exporter.capture()
        except SimulationError as err:
            failure = err
        finally:
            writer.close()
            if exporter is not None:
                exporter.close()
    if failure is not None:
        if stats_path and records:
            write_stats(stats_path, shot, arch, seed, started, records)
        note(f"stopped after {len(records)} frames; {out} holds them.")
        raise failure
    if stats_path:
        write_stats(stats_path, shot, arch, seed, started, records)
    last = records[-1]
    note(f"wrote {out}: {frames} frames, t = {last['t']:.2f} s, bonds broken "
         f"{sum(last['bonds_broken'].values())} of {shot.world.n_bonds}")
    if last["grid_overflow"]:
        note(f"warning: {last['grid_overflow']} times an element found its neighbour-grid cell or "
             f"contact list full and went without those contacts; raise solver.cell_capacity "
             f"or solver.neighbor_capacity.")
    return 0


def announce_backend():
    """Say on stderr which backend runs and why (called once the scene is built, so that bad
    input stays one sentence)."""
    if backend.chosen:
        note(backend.chosen)


def write_stats(path, shot, arch, seed, started, records, **extra):
    """The --stats JSON: scene, arch, seed, res, fps, wall_seconds, the resolved config
    (scene_config), `extra` (the window's events), and frames: one Shot.record per frame."""
    doc = {"scene": shot.scene.name, "arch": arch, "seed": seed, "res": list(shot.res),
           "fps": shot.fps, "wall_seconds": round(time.perf_counter() - started, 3),
           "config": scene_config(shot), "frames": records, **extra}
    with written_atomically(path) as temp, open(temp, "w") as f:
        json.dump(doc, f, indent=1)


def check_output_file(option, path, extension=None):
    """A file an option will write: its folder must exist and be writable."""
    if path is None:
        return
    extensions = (extension,) if isinstance(extension, str) else extension
    if extension and not path.endswith(extensions):
        raise UsageError(f"{option} {path!r} must end in {' or '.join(extensions)}.")
    folder = os.path.dirname(os.path.abspath(path))
    if not os.path.isdir(folder) or not os.access(folder, os.W_OK):
        raise UsageError(f"{option} {path!r}: the folder {folder!r} does not exist or is not writable.")


def check_usd():
    try:
        import pxr.Usd  # noqa: F401
    except ImportError:
        raise UsageError("--export-usd needs usd-core (pip install usd-core), which is not installed.") from None


def cmd_render(args):
    scene = scene_from_args(args)
    res = parse_res(args.res)
    check_output_file("--stats", args.stats)
    check_output_file("--export", args.export, ".npz")
    check_output_file("--export-usd", args.export_usd, (".usdc", ".usda", ".usd"))
    check_output_file("--cache", args.cache, ".npz")
    if args.export_usd:
        check_usd()
    if args.export_glb:
        check_writable(os.path.join(args.export_glb, ""))
    check_writable(args.out)
    arch = init_taichi(args.arch, args.seed)
    cache = None if args.cache is None else (args.cache, cache_meta(args, args.fps))
    return render_video(scene, res, args.frames, args.fps, args.out, args.stats, args.seed, arch,
                        look_options(args), {"npz": args.export, "glb": args.export_glb, "usd": args.export_usd},
                        cache=cache)


SCENE_OPTIONS = ("scene", "mesh", "map", "map_axis", "elements", "control", "dt")
"""The options that make the scene (scene_from_args): a cache records them for its replay."""


def cache_meta(args, fps) -> dict:
    """What `run --replay` needs to build the cached shot's scene again."""
    spec = {name: getattr(args, name) for name in SCENE_OPTIONS}
    for name in ("mesh", "map"):
        if spec[name] is not None:
            spec[name] = os.path.abspath(spec[name])
    return {"scene_options": spec, "seed": args.seed, "fps": fps}


def open_replay(args):
    """The cache `run --replay` names, with args' scene options and seed set from it."""
    from ti_sim.timeline import CacheReader
    try:
        reader = CacheReader(args.replay)
    except ValueError as err:
        raise UsageError(f"--replay: {err}.") from None
    if len(reader) < 2:
        raise UsageError(f"--replay: {args.replay!r} holds no rendered frames.")
    for name, value in reader.meta["scene_options"].items():
        setattr(args, name, value)
    args.seed = reader.meta["seed"]
    return reader


def look_options(args) -> dict:
    """How the dust is drawn (Shot's keyword arguments)."""
    return {"volume_method": args.volume, "volume_samples": args.volume_samples,
            "volume_downsample": args.volume_downsample, "camera": args.camera}


def scene_from_args(args):
    """The scene the command line names: --mesh (the user's asset) or --scene, with --map,
    --map-axis, --control and --dt applied."""
    if args.mesh is not None:
        from scenes.asset import asset_scene
        scene = asset_scene(args.mesh, args.map, args.map_axis, args.elements)
    else:
        scene = scene_named(args.scene)
        if args.map is not None:
            mode = scene.control.mode if scene.control.mode != "none" else "hierarchy"
            scene = dataclasses.replace(scene, control=replace(
                scene.control, map=args.map, map_axis=args.map_axis, mode=mode))
    return scene_named(scene, args.dt, args.control)


def scene_named(name, dt=None, control=None):
    """The scene called `name` (or a Scene), with the substep and the control mode
    overridden when --dt and --control are given."""
    try:
        scene = get_scene(name) if isinstance(name, str) else name
    except ValueError as err:
        raise UsageError(str(err)) from None
    if dt is not None:
        scene = dataclasses.replace(scene, solver=replace(scene.solver, dt=dt))
    if control is not None:
        scene = dataclasses.replace(scene, control=replace(scene.control, mode=control))
    return scene


def display_problem():
    """Why a window cannot open here, or None."""
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return "no display is available (DISPLAY is not set)"
    return None


def cmd_run(args):
    replay = open_replay(args) if args.replay else None
    fps = 30 if replay is None else replay.meta["fps"]
    scene = scene_from_args(args)
    res = parse_res(args.res)
    if args.screenshot:
        check_image_path(args.screenshot)
    check_output_file("--stats", args.stats)
    problem = None if args.headless else display_problem()
    arch = init_taichi(args.arch, args.seed)
    if problem is None:
        from app.window import WindowApp
        try:
            app = WindowApp(scene, res=res, seed=args.seed, headless=args.headless,
                            look=look_options(args), replay=replay, fps=fps,
                            timeline_mb=args.timeline_mb)
        except RuntimeError as err:  # GGUI raises RuntimeError when Vulkan cannot present
            problem = f"the window could not open ({str(err).splitlines()[0][:120]})"
        else:
            announce_backend()
            started, records = time.perf_counter(), []
            app.loop(max_frames=args.frames, screenshot=args.screenshot,
                     records=records if args.stats else None)
            if args.stats:
                write_stats(args.stats, app.shot, arch, args.seed, started, records,
                            events=app.events)
            return 0
    out = os.path.join("out", f"{scene.name}.mp4")
    note(f"{problem}: rendering {scene.name!r} to {out} instead.")
    check_writable(out)
    frames = args.frames or FALLBACK_FRAMES
    if replay is not None:
        frames = min(args.frames or len(replay), len(replay) - 1)
    return render_video(scene, res, frames, fps, out, args.stats, args.seed, arch, look_options(args),
                        replay=replay)


def cmd_bench(args):
    from bench import run_suite
    if args.res is not None:
        args.res = parse_res(args.res)
    if args.suite not in ("sim", "realtime", "scenes", "stress"):  # these run their measurements in subprocesses
        init_taichi(args.arch)
        announce_backend()
    return run_suite(args.suite, args)


def build_parser():
    parser = Parser(prog="main.py", description="Controllable multi-scale destruction in Taichi.")
    sub = parser.add_subparsers(dest="command", parser_class=Parser)

    def common(p):
        p.add_argument("--scene", default=DEFAULT_SCENE, help=f"scene name ({', '.join(SCENES)})")
        p.add_argument("--arch", default=default_arch(), choices=ARCHS,
                       help="Taichi backend (default auto: CUDA, else Vulkan on a hardware GPU, else "
                            "the CPU; $DESTRUCTION_ARCH sets another default)")
        p.add_argument("--res", default="640x360", help="image size WIDTHxHEIGHT")
        p.add_argument("--seed", default=0, type=non_negative_int, help="packing and jitter seed")
        p.add_argument("--dt", default=None, type=float,
                       help="substep in seconds (default: derived from the stability limit)")
        p.add_argument("--mesh", default=None,
                       help="your own mesh (any format trimesh reads) instead of --scene")
        p.add_argument("--map", default=None,
                       help="brittleness map image: red hard, blue brittle (or greyscale)")
        p.add_argument("--map-axis", default="z", choices=("x", "y", "z"),
                       help="axis the map is projected along (default z)")
        p.add_argument("--elements", default=3000, type=positive_int,
                       help="about this many elements for --mesh (default 3000)")
        p.add_argument("--control", default=None, choices=CONTROL_MODES,
                       help="how the brittleness map sets spring strengths: the hierarchy, "
                            "flat (by colour), or none (default: the scene's)")
        p.add_argument("--camera", default="home", choices=CAMERA_PRESETS,
                       help="the scene's own view (home) or one framing the object from the "
                            "front, back, side or top")
        p.add_argument("--volume", default="hull", choices=("hull", "slices"),
                       help="dust renderer: the hull ray marcher (default) or the slice baseline")
        p.add_argument("--volume-samples", default=None, type=positive_int,
                       help="hull: samples per dust-grid diagonal; slices: slice count "
                            "(default: a step of one cell; 64 slices)")
        p.add_argument("--volume-downsample", default=None, type=int, choices=(1, 2, 4),
                       help="hull: one ray per NxN pixels, upsampled by depth (default 2; 1 "
                            "marches every pixel)")

    run = sub.add_parser("run", help="interactive window")
    common(run)
    run.add_argument("--frames", type=positive_int, default=None,
                     help="quit after this many frames (default: run until closed)")
    run.add_argument("--screenshot", default=None, help="save the last frame to this PNG on exit")
    run.add_argument("--headless", action="store_true", help="GGUI without showing a window")
    run.add_argument("--stats", default=None,
                     help="on exit, write per-frame figures and the window's events as JSON here")
    run.add_argument("--replay", default=None, metavar="CACHE.npz",
                     help="play back a shot that `render --cache` wrote, without simulating it "
                          "(its scene and seed come from the cache)")
    run.add_argument("--timeline-mb", type=positive_int, default=None,
                     help="memory for the timeline of recent frames you can scrub back to "
                          "(default 2048 MB)")

    render = sub.add_parser("render", help="offscreen video: .mp4, .gif or a folder of PNGs")
    common(render)
    render.add_argument("--frames", type=positive_int, required=True)
    render.add_argument("--fps", type=positive_int, default=30)
    render.add_argument("--out", required=True, help="output .mp4, .gif, or folder for PNG frames")
    render.add_argument("--stats", default=None, help="write per-frame figures as JSON here")
    render.add_argument("--export", default=None,
                        help="write element poses, debris, the break log and dust as .npz here")
    render.add_argument("--export-glb", default=None,
                        help="write the Voronoi pieces with their animation as <scene>.glb into this folder")
    render.add_argument("--cache", default=None, metavar="CACHE.npz",
                        help="write the shot's timeline (every frame's whole state) here, for "
                             "`run --replay` to play back")
    render.add_argument("--export-usd", default=None,
                        help="write the shot as a USD stage (.usdc binary or .usda text): pieces, "
                             "debris instances, balls and dust, time-sampled")

    sub.add_parser("scenes", help="list the scenes")

    bench = sub.add_parser("bench", help="benchmarks (results in bench/results/)")
    bench.add_argument("suite", choices=SUITES, help="which benchmark")
    bench.add_argument("--arch", default=default_arch(), choices=ARCHS,
                       help="Taichi backend, as for run and render (default auto)")
    bench.add_argument("--sizes", default="1000,4000,16000,64000", help="element counts")
    bench.add_argument("--repeats", type=positive_int, default=None,
                       help="repetitions of each measurement (each suite has a default)")
    bench.add_argument("--res", default=None, help="render: image size WIDTHxHEIGHT (default 640x360)")
    bench.add_argument("--frames", type=positive_int, default=None,
                       help="frames to time (realtime) or soak (stress); each suite has a default")
    bench.add_argument("--baseline", default=None, metavar="REV",
                       help="realtime: also measure this git revision, interleaved, for a "
                            "before/after ratio from the same run")
    return parser


COMMANDS = {"run": cmd_run, "render": cmd_render, "scenes": cmd_scenes, "bench": cmd_bench}


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0].startswith("-") and argv[0] not in ("-h", "--help"):
        argv = ["run", *argv]
    args = build_parser().parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except (UsageError, BackendError, ConfigError, OutputError) as err:
        fail(str(err))
    except SimulationError as err:
        print(f"error: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt:
        note("interrupted.")
        return 130


if __name__ == "__main__":
    sys.exit(main())
