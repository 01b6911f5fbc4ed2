"""`python main.py bench stress`: the stable time step measured against the solver's bound,
violent inputs, and a long soak of the `wall` scene.

Sections (each measurement runs in a fresh subprocess, `python -m bench.stress WORKER --out
PATH` (bench/worker.py), so that a diverging or crashing case cannot take the others with it,
and resident memory belongs to one configuration):

- stable_dt: a jittered box packing (1.0 x 0.8 x 0.4 m at 0.1 m: 320 elements, 1835 bonds) of
  the wall's material with unbreakable bonds, gravity and ground off, a small random velocity
  and spin. The largest dt whose total energy (kinetic + elastic) stays within STABLE_GROWTH x
  its initial value over TRIAL_SUBSTEPS substeps is bisected (geometrically) and compared with
  the solver's bound World.dt_limit (ti_sim/step_bound.py: Gershgorin's row sums, the default
  solver.step_bound; it must be safe, stable at the bound, and within 2x, measured <= 2
  bound). Knobs:
  Young's modulus x {0.1, 1, 10} times density x {0.1, 1, 10}, the bond damping ratio, the
  shear ratio.
  Each case is also run at the spectral bound (the exact linear limit), where it must be
  stable too, and the undamped box and the energy test's lattice at either bound and at 0.8 and 0.9 of the
  spectral one for 10,000 substeps give the total energy's largest error there
  (`energy_errors`).
- contact_dt: the same bisection for contact-only bodies (one sphere bouncing, a pile of 100),
  with energy (kinetic + elastic + gravity) allowed ENERGY_MARGIN above its start.
- violent: the `wall` scene (as built for `render`: settled, crushing and dust on) hit at 1x,
  10x and 100x its ball's speed, a ball inside it at t = 0, capacities exceeded, a NaN written
  into one element, a dt above the stable limit; a 100-element pile dropped from 2 m; 216
  elements packed at 50 % overlap; zero-thickness meshes given to the CLI. Each either runs with
  bounded energy (never above ENERGY_MARGIN over its t = 0 value: input kinetic + initial elastic
  + gravity potential) and finite state, or stops with a clear one-sentence error.
- soak: the `wall` scene for --frames frames (default 20,000; `STRESS_FRAMES` in the environment
  when main.py does not pass --frames), each frame a display frame of 1/30 s capped at
  SOAK_SUBSTEPS substeps (slow motion, as the window does when it runs behind), dust stepped
  every frame, a ball thrown at a random point every SOAK_THROW_EVERY frames and the scene
  reset every SOAK_RESET_EVERY frames; the NaN guard runs every frame (World.advance), resident
  memory (VmRSS) is sampled from the end of a warm-up cycle to the end.

The cases are in bench/stress_cases.py (violent inputs, zero-thickness meshes, soak) and
bench/stress_dt.py (the bisections), shared with tests/test_stress.py, which runs their small
versions (size="small"); the table and plot are bench/stress_report.py's.
"""
import os
import sys
import tempfile
import time

from bench import machine_name, note
from bench import worker as workers
from bench.report import RESULTS, now, revision, spread, write_results
from app.backend import init_taichi, resolve_arch
from bench.stress_cases import (ENERGY_MARGIN, SOAK_FRAMES, SOAK_RESET_EVERY, SOAK_RSS_LIMIT_MB,
                                SOAK_SAMPLE_EVERY, SOAK_SUBSTEPS, SOAK_THROW_EVERY, STABLE_BOX,
                                STABLE_SPACING, VIOLENT, box_packing, cli_zero_thickness,
                                case_zero_thickness_packing, soak, zero_thickness_meshes)
from bench.stress_dt import (BISECT_ITERATIONS, BISECT_RANGE, CONFIRM_SUBSTEPS, STABLE_GROWTH,
                             TRIAL_SUBSTEPS, contact_cases, energy_errors, measure_contact_dt,
                             measure_stable_dt, stable_dt_cases)
from bench.stress_report import plot, print_tables
from ti_sim.config import ConfigError

WORKER_TIMEOUT_S = 3 * 3600
PROGRESS = ("stable_dt", "contact_dt", "soak")
"""Workers whose progress lines reach the terminal."""


# ----------------------------------------------------------------------------- workers
def measure(args) -> dict:
    """The worker: the section or violent case `args.name`, its result with the worker's
    seconds, backend and peak memory."""
    arch = init_taichi(args.arch)
    started = time.perf_counter()
    name = args.name
    if name == "stable_dt":
        packing = box_packing(STABLE_BOX, STABLE_SPACING)
        rows = []
        for case, knob, value, changes in stable_dt_cases():
            r = measure_stable_dt(changes, packing)
            r.update(case=case, knob=knob, value=value)
            rows.append(r)
            note(f"bench stress: stable dt, {case}: measured {r['measured_over_limit']:.3f} x dt_limit "
                 f"({r['dt_measured']:.3g} s vs {r['dt_limit']:.3g} s), {r['measured_over_spectral']:.4f} x the "
                 f"spectral bound, {r['seconds']:.1f} s")
        energy = energy_errors(packing)
        for r in energy:
            note(f"bench stress: energy error over {r['substeps']:,} substeps, undamped, {r['step_bound']} x "
                 f"{r['dt_safety']:g}: box {r['box_energy_error']:.3%} ({r['box_dt']:.3g} s), energy test's lattice "
                 f"{r['lattice_energy_error']:.3%} ({r['lattice_dt']:.3g} s)")
        result = {"rows": rows, "energy_errors": energy}
    elif name == "contact_dt":
        rows = []
        for case, count, restitution in contact_cases():
            r = measure_contact_dt(count, restitution)
            r.update(case=case)
            rows.append(r)
            note(f"bench stress: contact dt, {case}: measured {r['measured_over_limit']:.3f} x dt_limit, "
                 f"energy x{r['energy_ratio_at_dt_max']:.3g} at dt_max")
        result = {"rows": rows}
    elif name == "soak":
        def progress(k, total, rss, seconds):
            note(f"bench stress: soak frame {k}/{total}, RSS {rss:.1f} MB, {seconds:.0f} s")
        summary, samples = soak(args.frames, progress=progress)
        result = {"summary": summary, "samples": samples}
    elif name == "zero_thickness":
        rows = {}
        folder = tempfile.mkdtemp(prefix="stress-meshes-")
        for mesh, path in zero_thickness_meshes(folder).items():
            rc, lines, seconds = cli_zero_thickness(path)
            rows[mesh] = {"returncode": rc, "stderr": lines, "seconds": seconds}
        result = {"cli": rows, "build_packing": case_zero_thickness_packing()}
    else:
        result = VIOLENT[name]()
    result["worker_s"] = time.perf_counter() - started
    result["arch"] = arch
    result["peak_rss_mb"] = workers.peak_rss_mb()
    return result


def worker_arguments(parser):
    parser.add_argument("name")
    parser.add_argument("--arch", default="cpu")
    parser.add_argument("--frames", type=int, default=SOAK_FRAMES)


def run_worker(name, arch, frames=SOAK_FRAMES):
    """One worker subprocess (bench/worker.py); (result or None, seconds, error)."""
    return workers.run(["-m", "bench.stress", name, "--arch", arch, "--frames", str(frames)],
                       f"bench stress: {name!r}", timeout=WORKER_TIMEOUT_S, show_stderr=name in PROGRESS)


# ----------------------------------------------------------------------------- parent
def soak_frames(args) -> int:
    value = getattr(args, "frames", None) or os.environ.get("STRESS_FRAMES") or SOAK_FRAMES
    try:
        value = int(value)
    except ValueError:
        raise ConfigError(f"STRESS_FRAMES={value!r} is not a whole number of frames.") from None
    if value < 2 * SOAK_SAMPLE_EVERY:
        raise ConfigError(f"the soak needs at least {2 * SOAK_SAMPLE_EVERY} frames, got {value}.")
    return value


def run(args) -> int:
    arch = resolve_arch(getattr(args, "arch", "cpu"))
    if arch not in ("cpu", "cuda", "vulkan", "gpu"):
        arch = "cpu"
    frames = soak_frames(args)
    when = now()
    started = time.perf_counter()
    rows, failures, sections, energy = [], [], {}, None

    note("bench stress: stable dt of the bonded network (15 materials, bisection) ...")
    result, seconds, error = run_worker("stable_dt", arch)
    if result is None:
        failures.append(f"stable_dt: {error}")
    else:
        sections["stable_dt_s"] = seconds
        energy = result["energy_errors"]
        for r in result["rows"]:
            ms = spread(r["ms_per_substep"])
            rows.append({"section": "stable_dt", "knob": r["knob"], "value": r["value"], "case": r["case"],
                         "ms": ms["median"], "ms_spread": [ms["min"], ms["max"]], "ms_unit": "per substep",
                         "error": r["measured_over_limit"],
                         "error_measure": "largest stable dt measured / the solver's dt_limit "
                                          "(safe when stable at 1, within 2x when <= 2)",
                         "passes": bool(r["safe"] and r["within_2x"] and r["stable_at_spectral"]),
                         **{k: v for k, v in r.items() if k not in ("case", "knob", "value", "ms_per_substep")}})

    note("bench stress: stable dt of contacts (unbonded spheres) ...")
    result, seconds, error = run_worker("contact_dt", arch)
    if result is None:
        failures.append(f"contact_dt: {error}")
    else:
        sections["contact_dt_s"] = seconds
        for r in result["rows"]:
            ms = spread(r["ms_per_substep"])
            rows.append({"section": "contact_dt", "knob": "contact", "value": r["case"], "case": r["case"],
                         "ms": ms["median"], "ms_spread": [ms["min"], ms["max"]], "ms_unit": "per substep",
                         "error": r["measured_over_limit"],
                         "error_measure": f"largest dt keeping E = kinetic + elastic + gravity within "
                                          f"{ENERGY_MARGIN:.0%} of its start / the solver's dt_limit",
                         "passes": bool(r["safe"] and r["within_2x"]),
                         **{k: v for k, v in r.items() if k not in ("case", "ms_per_substep")}})

    violent_started = time.perf_counter()
    for name in VIOLENT:
        note(f"bench stress: violent input: {name} ...")
        result, seconds, error = run_worker(name, arch)
        if result is None:
            failures.append(f"{name}: {error}")
            rows.append({"section": "violent", "knob": "violent input", "value": name, "case": name,
                         "ms": None, "error": None, "error_measure": "max E(t) / E(0) - 1",
                         "outcome": f"worker failed: {error}", "passes": False})
            continue
        result["process_s"] = seconds
        rows.append({"section": "violent", "knob": "violent input", "value": name, "case": name,
                     "ms": result["ms_per_frame"], "ms_unit": "per frame",
                     "error": result["max_energy_ratio"] - 1.0,
                     "error_measure": "max over frames of E(t) / E(0) - 1, E = kinetic + elastic + gravity "
                                      "potential above the ground of elements and balls; E(0) = input kinetic "
                                      f"+ initial elastic + potential (bounded when <= {ENERGY_MARGIN})",
                     **{k: v for k, v in result.items() if k not in ("ms_per_frame",)}})
        note(f"bench stress:   {rows[-1]['outcome']}, max E/E0 {result['max_energy_ratio']:.4g}, "
             f"{result['frames_run']} frames, {seconds:.0f} s" + (f"; {result['message']}" if result["message"] else ""))
    note("bench stress: zero-thickness meshes through the CLI ...")
    result, seconds, error = run_worker("zero_thickness", arch)
    if result is None:
        failures.append(f"zero_thickness: {error}")
    else:
        for mesh, r in result["cli"].items():
            one_line = len(r["stderr"]) == 1 and r["stderr"][0].startswith("error: ")
            traceback = any("Traceback" in line for line in r["stderr"])
            rows.append({"section": "violent", "knob": "zero-thickness mesh (CLI)", "value": mesh,
                         "case": f"zero-thickness mesh: {mesh}", "ms": 1e3 * r["seconds"], "ms_unit": "per CLI run",
                         "error": 0.0 if (r["returncode"] == 2 and one_line and not traceback) else 1.0,
                         "error_measure": "0 when main.py exits with status 2 and one 'error: ...' sentence "
                                          "(no traceback), else 1",
                         "outcome": "stopped" if r["returncode"] == 2 else f"exit {r['returncode']}",
                         "passes": r["returncode"] == 2 and one_line and not traceback,
                         "returncode": r["returncode"], "message": " | ".join(r["stderr"])[:400]})
        for mesh, r in result["build_packing"].items():
            rows.append({"section": "violent", "knob": "zero-thickness mesh (build_packing)", "value": mesh,
                         "case": f"build_packing: {mesh}", "ms": None, "error": 0.0 if r["error"] else 1.0,
                         "error_measure": "0 when build_packing raises ConfigError, else 1",
                         "outcome": "stopped" if r["error"] else "accepted", "passes": bool(r["error"]),
                         "message": r["error"]})
    sections["violent_s"] = time.perf_counter() - violent_started

    note(f"bench stress: soak, {frames} frames of `wall` at {SOAK_SUBSTEPS} substeps per frame "
         f"(after a {SOAK_RESET_EVERY}-frame warm-up) ...")
    soak_result, seconds, error = run_worker("soak", arch, frames=frames)
    soak_doc = None
    if soak_result is None:
        failures.append(f"soak: {error}")
    else:
        s = soak_result["summary"]
        s["process_s"] = seconds
        soak_doc = soak_result
        rows.append({"section": "soak", "knob": "soak frames", "value": s["frames_done"], "case": "soak",
                     "ms": s["ms_per_frame"], "ms_spread": s["ms_spread"], "ms_unit": "per frame",
                     "error": s["rss_growth_mb"],
                     "error_measure": "resident memory (VmRSS) at the end minus after the warm-up cycle, MB",
                     "outcome": "no NaN" if s["error"] is None and s["state_finite"] else f"failed: {s['error']}",
                     "passes": (s["error"] is None and s["state_finite"] and s["frames_done"] == frames
                                and s["max_energy_over_budget"] <= 1.0 + ENERGY_MARGIN
                                and s["rss_growth_mb"] < SOAK_RSS_LIMIT_MB),
                     "passes_when": f"no error, finite, every sample's energy <= {1 + ENERGY_MARGIN:g} x (the "
                                    f"wall at rest + the balls thrown since the reset), RSS growth < "
                                    f"{SOAK_RSS_LIMIT_MB:g} MB",
                     **{k: v for k, v in s.items() if k not in ("ms_per_frame", "ms_spread")}})

    doc = {"suite": "stress", "machine": machine_name(), "arch": arch, "when": when,
           "revision": revision(), "rows": rows, "failures": failures,
           "soak_samples": soak_doc["samples"] if soak_doc else None, "energy_errors": energy,
           "seconds": {**sections, "total": time.perf_counter() - started},
           "method": {"energy_margin": ENERGY_MARGIN, "stable_growth": STABLE_GROWTH,
                      "trial_substeps": TRIAL_SUBSTEPS, "bisect_range_x_dt_limit": BISECT_RANGE,
                      "bisect_iterations": BISECT_ITERATIONS, "confirm_substeps": CONFIRM_SUBSTEPS,
                      "stable_box_m": STABLE_BOX, "stable_spacing_m": STABLE_SPACING,
                      "soak": {"frames": frames, "substeps_per_frame": SOAK_SUBSTEPS,
                               "throw_every": SOAK_THROW_EVERY, "reset_every": SOAK_RESET_EVERY,
                               "sample_every": SOAK_SAMPLE_EVERY},
                      "note": __doc__.split("\n\n")[1]}}
    path = write_results("stress", doc, default=float)
    print_tables(doc)
    plot(doc, os.path.join(RESULTS, "stress.png"))
    note(f"bench stress: wrote {path} and stress.png in {time.perf_counter() - started:.0f} s")
    return 0 if not failures else 1


if __name__ == "__main__":
    sys.exit(workers.main(sys.argv[1:], "python -m bench.stress", worker_arguments, measure))
