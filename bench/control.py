"""Control of the broken shape: the statue under the hierarchy and the flat map, across impact
speeds. For each control mode and speed the statue is reset, struck in the chest by the
scene's ball, and measured DURATION s later (the impact and its aftermath, before the pieces
land): fragments (connected components of intact bonds), the element-weighted median
fragment size, the broken share of the bonds inside the regions the map marks hard, the
share of hard regions left in one piece and still attached to a larger fragment.
The `wall` scene's map (a hard disc beside where its ball strikes) is run once per mode,
`none` included, at the scene's own ball speed.
Results: bench/results/control.json and control.png.
"""
import dataclasses
import os
import time

from bench import ensure_taichi, machine_name, note
from bench.report import RESULTS, now, pyplot, save_figure, write_results
from scenes import get_scene
from scenes.statue import SCENE, ball
from ti_sim.build import build_simulation
from ti_sim.control import trial

SPEEDS = (4.0, 8.0, 16.0, 24.0)
MODES = ("hierarchy", "flat")
DURATION = 0.4




def measure(built, projectile, mode):
    """One trial (ti_sim.control.trial) as a result row."""
    started = time.perf_counter()
    r = trial(built.world, built.control, dataclasses.replace(projectile, time=0.0), mode, DURATION)
    speed = float(sum(v * v for v in projectile.velocity) ** 0.5)
    row = {"scene": built.scene.name, "control": mode, "speed": speed, "duration": DURATION,
           "hard_broken_share": r["hard_broken_share"],
           "hard_regions_intact": r["hard_regions_intact"],
           "hard_regions_attached": r["hard_regions_attached"],
           "fragments": r["fragments"],
           "median_fragment_elements": r["median_fragment_elements"],
           "largest_fragments": r["largest_fragments"], "hard_regions": r["hard_regions"],
           "wall_seconds": time.perf_counter() - started}
    note(f"{row['scene']:6s} {mode:9s} {speed:5.1f} m/s: {row['fragments']:4d} fragments, d50 "
         f"{row['median_fragment_elements']:5.0f}, hard broken {row['hard_broken_share']:.3f}, "
         f"intact {row['hard_regions_intact']:.2f}")
    return row


def run(args=None):
    arch = ensure_taichi()
    built = build_simulation(SCENE)
    rows = [measure(built, ball(speed), mode) for mode in MODES for speed in SPEEDS]
    wall = build_simulation(get_scene("wall"))
    rows += [measure(wall, wall.scene.projectiles[0], mode) for mode in MODES + ("none",)]
    out = {"suite": "control", "arch": arch, "machine": machine_name(), "when": now(), "scene": SCENE.name,
           "elements": built.world.n_elements, "bonds": built.world.n_bonds,
           "control_config": dataclasses.asdict(SCENE.control), "rows": rows}
    write_results("control", out)
    _plot(rows)
    print(f"{'scene':6s} {'control':9s} {'speed':>6s} {'fragments':>9s} {'d50':>6s} {'hard broken':>11s} "
          f"{'in one piece':>12s} {'attached':>8s}  largest fragments")
    for r in rows:
        print(f"{r['scene']:6s} {r['control']:9s} {r['speed']:6.1f} {r['fragments']:9d} "
              f"{r['median_fragment_elements']:6.0f} {r['hard_broken_share']:11.3f} "
              f"{r['hard_regions_intact']:12.2f} {r['hard_regions_attached']:8.2f}  "
              f"{r['largest_fragments'][:6]}")
    return 0


def _plot(rows):
    plt = pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    for mode, marker in zip(MODES, "os"):
        sel = [r for r in rows if r["control"] == mode and r["scene"] == "statue"]
        speeds = [r["speed"] for r in sel]
        axes[0].plot(speeds, [r["fragments"] for r in sel], marker=marker, label=mode)
        axes[1].plot(speeds, [r["median_fragment_elements"] for r in sel], marker=marker, label=mode)
        axes[2].plot(speeds, [r["hard_broken_share"] for r in sel], marker=marker, label=mode)
    for ax, title in zip(axes, ("fragments", "element-weighted median fragment (elements)",
                                "broken share of hard-region bonds")):
        ax.set_xlabel("impact speed on the statue, m/s")
        ax.set_title(title, fontsize=9)
        ax.legend()
    axes[1].set_yscale("log")
    save_figure(fig, os.path.join(RESULTS, "control.png"), dpi=90)


if __name__ == "__main__":
    run()
