"""`python main.py bench render`: the time to draw a frame against its image error, per setting.

Each scene is simulated to FIRST_FRAME (after the impact, with dust and debris where the
scene has them) and its states of FLICKER_FRAMES consecutive frames are kept (Shot.snapshot).
Every setting then draws those same states at --res (default 640x360): a Shot built with the
setting, the states restored, drawn (shadow maps, raster, shading, volume) and turned into
the 8-bit picture (composite), --repeats times (default 3). The dust step is simulation and
is not a render setting: its time is given per scene beside the table.

Error, against the reference (today's settings with 4x the samples: 2x2 supersampling, shadow
maps of twice the side, 4x the volume samples per ray), on the 8-bit display image in [0, 1]:
- rmse: over every pixel and channel of every kept frame;
- tile_rmse: the worst 8x8 tile of any frame (a local artefact that the mean hides);
- flicker: the RMSE of the error's change from one frame to the next (temporal noise; a
  constant bias does not flicker);
- rmse_vs_default, tile_rmse_vs_default: the same against the default's pictures, i.e. the
  error the setting alone adds or removes.
THRESHOLD is 8-bit quantisation noise, 1/255/sqrt(12): a setting whose rmse is below it
differs from the reference by less than rounding to 8 bits does. A saving becomes the default
when, on every scene, its rmse, worst tile and flicker against the reference are each within
1% of the default's, and what it adds against the default (rmse_vs_default) is below the
default's own sampling error (the default against twice the volume samples).
Results: bench/results/render.json and render.png (time against rmse, the default marked);
another --res writes render_WxH.json and .png.
"""
import math
import statistics
import time

import numpy as np

from bench import ensure_taichi, machine_name, note
from bench.report import fmt, now, print_header, pyplot, revision, save_figure, write_results, RESULTS

SCENES = ("wall", "spotlight", "pillar")
FIRST_FRAME = 15           # wall and pillar: the ball has struck, dust and debris are out
FLICKER_FRAMES = 3
THRESHOLD = 1.0 / 255.0 / math.sqrt(12.0)
DEFAULT = {"ssaa": 1, "shadow_scale": 1.0, "volume_scale": 1.0, "volume_downsample": 2}
REFERENCE = {"ssaa": 2, "shadow_scale": 2.0, "volume_scale": 4.0, "volume_downsample": 1}
SETTINGS = (
    ("default", DEFAULT),
    ("volume samples x0.5", dict(DEFAULT, volume_scale=0.5)),
    ("volume samples x2", dict(DEFAULT, volume_scale=2.0)),
    ("volume every pixel", dict(DEFAULT, volume_downsample=1)),
    ("volume 1 ray/4x4 px", dict(DEFAULT, volume_downsample=4)),
    ("shadow maps x0.5", dict(DEFAULT, shadow_scale=0.5)),
    ("shadow maps x2", dict(DEFAULT, shadow_scale=2.0)),
    ("ssaa 2x2", dict(DEFAULT, ssaa=2)),
    ("reference", REFERENCE),
)


def image_errors(frames, reference) -> dict:
    """rmse, tile_rmse (worst 8x8 tile) and flicker of uint8 frames against the reference's."""
    err = [a.astype(np.float64) / 255.0 - b.astype(np.float64) / 255.0 for a, b in zip(frames, reference)]
    rmse = math.sqrt(float(np.mean([np.mean(e * e) for e in err])))
    tile = 0.0
    for e in err:
        h, w = (e.shape[0] // 8) * 8, (e.shape[1] // 8) * 8
        tiles = (e[:h, :w] ** 2).reshape(h // 8, 8, w // 8, 8, e.shape[2]).mean(axis=(1, 3, 4))
        tile = max(tile, math.sqrt(float(tiles.max())))
    change = [b - a for a, b in zip(err, err[1:])]
    flicker = math.sqrt(float(np.mean([np.mean(c * c) for c in change]))) if change else 0.0
    return {"rmse": rmse, "tile_rmse": tile, "flicker": flicker}


def draw_states(scene, states, res, setting, repeats):
    """The pictures of `states` drawn with `setting`, and the per-frame stage times (ms)."""
    from app.shot import Shot
    shot = Shot(scene, res=res, ssaa=setting["ssaa"], shadow_scale=setting["shadow_scale"],
                volume_downsample=setting["volume_downsample"])
    if shot.volume is not None and setting["volume_scale"] != 1.0:
        default_samples = shot.volume.grid_diagonal() / (shot.volume.config.target_step * shot.world.dust.h)
        shot.volume_samples = max(1, int(round(default_samples * setting["volume_scale"])))
    pictures, stages = [], {name: [] for name in ("raster", "volume", "composite", "frame")}
    for index, state in states:
        shot.show(index, state)
        shot.draw()
        shot.display_image()   # warm-up: every kernel compiled for this state
        for _ in range(repeats):
            start = time.perf_counter()
            shot.draw()
            picture = shot.display_image()
            stages["frame"].append(1e3 * (time.perf_counter() - start))
            for name in ("raster", "volume", "composite"):
                stages[name].append(shot.ms[name])
        pictures.append(picture)
    return pictures, stages


def run(args) -> int:
    from app.shot import Shot
    from scenes import get_scene
    arch = ensure_taichi()
    res = getattr(args, "res", None) or (640, 360)
    repeats = args.repeats or 3
    rows, dust_ms = [], {}
    for name in SCENES:
        scene = get_scene(name)
        sim_shot = Shot(scene, res=(64, 36))
        states, dust = [], []
        for k in range(FIRST_FRAME + FLICKER_FRAMES):
            sim_shot.step()
            dust.append(sim_shot.ms["dust"])
            if k >= FIRST_FRAME:
                states.append((sim_shot.frame_index, sim_shot.snapshot()))
        dust_ms[name] = statistics.median(dust[FIRST_FRAME:])
        note(f"bench render: {name}: simulated {FIRST_FRAME + FLICKER_FRAMES} frames")
        drawn = {label: draw_states(scene, states, res, setting, repeats) for label, setting in SETTINGS}
        reference = drawn["reference"][0]
        for label, setting in SETTINGS:
            pictures, stages = drawn[label]
            row = {"scene": name, "setting": label, **setting, "res": f"{res[0]}x{res[1]}",
                   "ms": statistics.median(stages["frame"]),
                   "ms_spread": [min(stages["frame"]), max(stages["frame"])],
                   **{f"ms_{stage}": statistics.median(stages[stage]) for stage in ("raster", "volume", "composite")},
                   **image_errors(pictures, reference), "default": label == "default"}
            added = image_errors(pictures, drawn["default"][0])   # what the setting alone changes
            row["rmse_vs_default"], row["tile_rmse_vs_default"] = added["rmse"], added["tile_rmse"]
            row["below_threshold"] = row["rmse"] < THRESHOLD
            rows.append(row)
            note(f"bench render: {name} {label}: {row['ms']:.1f} ms, rmse {row['rmse']:.2e}")
    print_header(f"{'scene':<10} {'setting':<20} {'ms':>7} {'spread':>15} {'raster':>7} {'volume':>7} "
                 f"{'comp':>6} {'rmse':>9} {'tile':>9} {'flicker':>9} {'vs default':>10} {'its tile':>9}")
    for r in rows:
        print(f"{r['scene']:<10} {r['setting']:<20} {fmt(r['ms'], '.1f'):>7} "
              f"{'[' + fmt(r['ms_spread'][0], '.1f') + ', ' + fmt(r['ms_spread'][1], '.1f') + ']':>15} "
              f"{fmt(r['ms_raster'], '.1f'):>7} {fmt(r['ms_volume'], '.1f'):>7} {fmt(r['ms_composite'], '.1f'):>6} "
              f"{fmt(r['rmse'], '.2e'):>9} {fmt(r['tile_rmse'], '.2e'):>9} {fmt(r['flicker'], '.2e'):>9} "
              f"{fmt(r['rmse_vs_default'], '.2e'):>10} {fmt(r['tile_rmse_vs_default'], '.2e'):>9}")
    print(f"threshold (8-bit quantisation noise): rmse {THRESHOLD:.2e}; dust step per frame (simulation, "
          f"not drawn): " + ", ".join(f"{k} {v:.1f} ms" for k, v in dust_ms.items()))
    doc = {"suite": "render", "machine": machine_name(), "arch": arch, "when": now(), "revision": revision(),
           "res": f"{res[0]}x{res[1]}", "first_frame": FIRST_FRAME, "frames": FLICKER_FRAMES,
           "repeats": repeats, "threshold_rmse": THRESHOLD, "reference": REFERENCE, "dust_step_ms": dust_ms,
           "rows": rows}
    name = "render" if res == (640, 360) else f"render_{res[0]}x{res[1]}"   # the default size keeps the plain name
    note(f"bench render: wrote {write_results(name, doc)}")
    plot(rows, f"{RESULTS}/{name}.png")
    return 0


def plot(rows, path):
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(7.5, 4.5))
    markers = dict(zip(SCENES, "os^"))
    for r in rows:
        if r["setting"] == "reference":
            continue
        ax.scatter(r["ms"], max(r["rmse"], 1e-6), marker=markers[r["scene"]], s=70 if r["default"] else 30,
                   facecolors="none" if not r["default"] else "C3", edgecolors="C3" if r["default"] else "C0")
        ax.annotate(r["setting"].replace("volume samples", "vol").replace("shadow maps", "shadow"),
                    (r["ms"], max(r["rmse"], 1e-6)), fontsize=6, xytext=(3, 2), textcoords="offset points")
    ax.axhline(THRESHOLD, color="grey", lw=0.8, ls="--")
    ax.text(ax.get_xlim()[0], THRESHOLD, " 8-bit noise", fontsize=7, va="bottom", color="grey")
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.set_xlabel("ms to draw a frame (shadow maps, raster, volume, composite), median")
    ax.set_ylabel("display RMSE against the 4x reference")
    handles = [plt.Line2D([], [], marker=markers[s], ls="", color="C0", label=s) for s in SCENES]
    handles.append(plt.Line2D([], [], marker="o", ls="", color="C3", label="default"))
    ax.legend(handles=handles, fontsize=7)
    save_figure(fig, path, title="bench render: time against image error per setting")
