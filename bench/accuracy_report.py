"""The table, the plot and the why-the-default sentences of `bench accuracy`, from its rows
and the summaries of its simulation, dust and rendering parts (bench/accuracy.py)."""
from bench.report import pyplot, save_figure


# ----------------------------------------------------------------------------- why the defaults
def _find(rows, knob, value=None, default=None):
    for r in rows:
        if r["knob"] == knob and not r.get("reference") and (value is None or r["value"] == value) \
                and (default is None or r["default"] == default):
            return r
    return None


CHEAPER_WHEN_LARGER = ("dt_safety", "sleep_speed", "stiffness_scale")


def _neighbours(rows, knob):
    """(cheaper setting, default, dearer setting) of a sweep, by value (ms can be noisy)."""
    sign = -1 if knob in CHEAPER_WHEN_LARGER else 1
    sweep = sorted((r for r in rows if r["knob"] == knob and not r.get("reference")),
                   key=lambda r: sign * r["value"])
    k = next(i for i, r in enumerate(sweep) if r["default"])
    return (sweep[k - 1] if k > 0 else None), sweep[k], (sweep[k + 1] if k + 1 < len(sweep) else None)


SHORT = {"broken_bonds_l1": "broken-bond curve", "fragment_w1_log10": "fragment sizes",
         "debris_mass_rel": "debris mass", "dust_mass_rel": "dust mass", "ball_m": "ball centre",
         "centre_of_mass_m": "centre of mass", "mass_l1": "dust mass L1 per block",
         "residual": "divergence residual"}


def _over_floor(row, floor) -> dict:
    return {k: row["errors"][k] / floor[k] if floor[k] > 0 else float("inf") for k in floor}


def _fewer(row, default) -> str:
    """The substep saving of `row` against the default, from the counts (the ms of a shared
    machine are noisy; the counts are what the knob changes)."""
    saved = 1.0 - row["substeps_per_frame"] / default["substeps_per_frame"]
    return f"{100 * saved:.0f}% fewer substeps"


def why_defaults(rows, sim, dust, render) -> dict:
    """One sentence per knob, from the measurements: what the default costs and errs, and
    what the neighbouring settings would change."""
    out = {}
    cheaper, d, dearer = _neighbours(rows, "dt_safety")
    floor = sim["chaos_floor"]
    ratios = _over_floor(d, floor)
    above = {k: v for k, v in ratios.items() if v > 2.0}
    text = (f"dt_safety {d['value']:g} of the stable step bound: {d['substeps_per_frame']} substeps and "
            f"{d['ms']:.0f} ms per frame, impact position error {d['error']:.2g} m "
            f"({d['position_rms_over_spacing']:.1e} of the spacing)")
    named = lambda r: f" (the {r['bound']} bound)" if r.get("bound", d.get("bound")) != d.get("bound") else ""
    if dearer:
        text += (f"; {dearer['value']:.3g}{named(dearer)} takes {dearer['substeps_per_frame']} substeps "
                 f"({dearer['ms'] / d['ms']:.1f}x the time) for {dearer['error']:.2g} m")
    if not above:
        text += ("; after fracture every aggregate error is within 2x of the chaos floor (the mean effect of "
                 "a 0.1 mm nudge of the ball on the default or the reference), so a smaller dt buys "
                 "nothing measurable there")
    else:
        text += "; after fracture " + ", ".join(f"{SHORT[k]} {v:.1f}x" for k, v in above.items()) + \
                " the chaos floor"
        if dearer:
            text += f" ({dearer['value']:g}: " + ", ".join(
                f"{_over_floor(dearer, floor)[k]:.1f}x" for k in above) + ")"
    if cheaper:
        worst = max(_over_floor(cheaper, floor).items(), key=lambda kv: kv[1])
        text += (f"; {cheaper['value']:.3g}{named(cheaper)} takes {_fewer(cheaper, d)} ({cheaper['ms']:.0f} ms), "
                 f"{SHORT[worst[0]]} {worst[1]:.1f}x the floor")
    out["dt_safety"] = text + "."
    cheaper, d, dearer = _neighbours(rows, "sleep_speed")

    def sleep_run(r):
        worst = max(_over_floor(r, floor).items(), key=lambda kv: kv[1])
        return (f"{r['ms']:.0f} ms per frame, {r['observed']['elements_asleep']} elements asleep at the end, "
                f"largest aggregate error {SHORT[worst[0]]} {worst[1]:.1f}x the floor")
    text = f"sleep_speed {d['value']:g} m/s: {sleep_run(d)}"
    for other in (dearer, cheaper):
        if other:
            text += f"; {other['value']:g}{' (off)' if other['value'] == 0 else ''}: {sleep_run(other)}"
    out["sleep_speed"] = text + "."
    soft = sorted((r for r in rows if r["knob"] == "stiffness_scale" and r["value"] < 1), key=lambda r: -r["value"])
    d = _find(rows, "stiffness_scale", default=True)
    if soft:
        s = soft[0]
        out["stiffness_scale"] = (
            f"1 (the scene's E = {sim['youngs_modulus_pa']:.3g} Pa, already soft for a stable step "
            f"near 1e-4 s): E x {s['value']:g} takes {_fewer(s, d)} ({s['ms']:.0f} vs {d['ms']:.0f} ms) but "
            f"moves the impact {s['error']:.2g} m RMS (default dt: {d['error']:.2g} m) and changes the "
            f"fracture (broken-bond curve {s['errors']['broken_bonds_l1']:.2f} vs "
            f"{d['errors']['broken_bonds_l1']:.2f}); a model change, its error does not vanish with dt.")
    for knob, measure in (("dust_resolution", "mass_l1"), ("pressure_iterations", "residual")):
        cheaper, d, dearer = _neighbours(rows, knob)
        text = f"{d['value']}: {d['ms']:.0f} ms per dust frame, {SHORT[measure]} {d['error']:.2g}"
        for other in (cheaper, dearer):
            if other:
                text += f"; {other['value']}: {other['ms']:.0f} ms, {other['error']:.2g}"
        out[knob] = text + "."
    for knob in ("hull_samples", "slices"):
        cheaper, d, dearer = _neighbours(rows, knob)
        text = f"{d['value']} per grid diagonal" if knob == "hull_samples" else f"{d['value']} slices"
        if knob == "hull_samples":
            step = render["target_step_cells"]
            text += f" (a step of {step:g} cell{'' if step == 1 else 's'})"
        text += f": {d['ms']:.0f} ms at {d['res']}, image RMSE {d['error']:.2g}"
        for other in (cheaper, dearer):
            if other:
                text += f"; {other['value']}: {other['ms']:.0f} ms, {other['error']:.2g}"
        out[knob] = text + "."
    return out


# ----------------------------------------------------------------------------- output
def print_table(rows, sim, dust, render):
    floor = sim["chaos_floor"]
    divisor = round(sim["default_dt_s"] / sim["reference_dt_s"])
    print(f"simulation: {sim['scene']} ({sim['elements']} elements), reference dt {sim['reference_dt_s']:.3g} s "
          f"(default / {divisor}); ms per 1/30 s frame (sim + dust), median [min, max] over "
          f"{sim['fracture_frames']} frames")
    print("  elastic: position RMS, largest over the impact's frame ends (bonds unbreakable); after fracture "
          f"({sim['fracture_frames']} frames): bonds = broken-bond curve L1, frag = fragment sizes W1 of log10 "
          "(decades), debris/dust = mass rel., ball = ball centre")
    head = (f"  {'knob':<16}{'value':>7} {'dt s':>9} {'sub':>5} {'ms':>7} {'[min, max]':>15} {'elastic m':>10} "
            f"{'/spacing':>9} {'bonds':>7} {'frag':>6} {'debris':>7} {'dust':>7} {'ball m':>8}")
    print(f"  (the reference's elements move {sim['reference_elastic_motion_m'][-1]:.3g} m RMS in the "
          f"{sim['elastic_frames']} elastic frames; spacing {sim['spacing_m']:g} m)")
    print(head)
    for knob in ("dt_safety", "sleep_speed", "stiffness_scale"):
        for r in sorted((r for r in rows if r["knob"] == knob), key=lambda r: -r["value"]):
            e = r.get("errors")
            mark = "*" if r["default"] else ("R" if r["reference"] else " ")
            cells = (f"{r['error']:10.2e} {r.get('position_rms_over_spacing', 0.0):9.1e} "
                     f"{e['broken_bonds_l1']:7.3f} {e['fragment_w1_log10']:6.3f} {e['debris_mass_rel']:7.3f} "
                     f"{e['dust_mass_rel']:7.3f} {e['ball_m']:8.1e}") if e else f"{'(reference)':>10}"
            print(f" {mark}{knob:<16}{r['value']:>7g} {r['dt']:9.3g} {r['substeps_per_frame']:5d} {r['ms']:7.0f} "
                  f"[{r['ms_spread'][0]:6.0f},{r['ms_spread'][1]:6.0f}] {cells}")
    runs = sim["chaos_floor_runs"] + sim.get("chaos_floor_reference_runs", [])
    top = {k: max(f[k] for f in runs) for k in floor}
    print(f"  chaos floor, 0.1 mm ball nudges, the larger mean of the default's and the reference's "
          f"{len(sim['chaos_floor_runs'])} (largest of all): "
          + ", ".join(f"{name} {floor[k]:.3f} ({top[k]:.3f})" for name, k in
                      (("bonds", "broken_bonds_l1"), ("frag", "fragment_w1_log10"), ("debris", "debris_mass_rel"),
                       ("dust", "dust_mass_rel"), ("ball m", "ball_m"))))
    if "paired_errors" in sim:
        pairs = sim["paired_error_runs"]
        print(f"  the default against the reference with the same ball, mean [min, max] of {len(pairs)} pairs: "
              + ", ".join(f"{name} {sim['paired_errors'][k]:.3f} [{min(p[k] for p in pairs):.3f}, "
                          f"{max(p[k] for p in pairs):.3f}]" for name, k in
                          (("bonds", "broken_bonds_l1"), ("frag", "fragment_w1_log10"),
                           ("debris", "debris_mass_rel"), ("dust", "dust_mass_rel"), ("ball m", "ball_m"))))
    print(f"\ndust: {dust['workload']}, {dust['frames']} frames; reference {dust['resolution_reference'][0]} cells / "
          f"{dust['resolution_reference'][1]} iterations (resolution), {dust['iteration_reference']} iterations "
          f"(iterations); ms per DustGrid.step, median [min, max]")
    print(f"  mass L1: mass per {dust['block_m']:g} m block; density L1: on the reference's cells; both over "
          "the reference's mass")
    print(f"  {'knob':<20}{'value':>6} {'iters':>6} {'ms':>8} {'[min, max]':>17} {'mass L1':>10} {'density L1':>11} "
          f"{'centroid m':>11} {'residual':>10} {'mass rel':>9}")
    for knob in ("dust_resolution", "pressure_iterations"):
        for r in sorted((r for r in rows if r["knob"] == knob), key=lambda r: r["value"]):
            mark = "*" if r["default"] else ("R" if r["reference"] else " ")
            print(f" {mark}{knob:<20}{r['value']:>6} {r['iterations']:>6} {r['ms']:8.1f} "
                  f"[{r['ms_spread'][0]:7.1f},{r['ms_spread'][1]:7.1f}] {r['mass_l1']:10.3e} {r['density_l1']:11.3e} "
                  f"{r['centroid_m']:11.3e} {r['residual']:10.2e} {r['mass_rel']:9.2e}")
    rerun = dust["reference_rerun"]
    print(f"  the resolution reference run again: mass L1 {rerun['mass_l1']:.2e}, density L1 "
          f"{rerun['density_l1']:.2e} (float atomics make reruns differ slightly)")
    print(f"\nrendering: {render['workload']}; image RMSE against {render['reference_samples']} samples; "
          f"ms median of renders")
    print(f"  {'knob':<14}{'value':>6} {'ms':>8} {'rmse':>10} {'max error':>10}")
    for knob in ("hull_samples", "slices"):
        for r in sorted((r for r in rows if r["knob"] == knob), key=lambda r: r["value"]):
            mark = "*" if r["default"] else " "
            print(f" {mark}{knob:<14}{r['value']:>6} {r['ms']:8.1f} {r['error']:10.2e} {r['max_error']:10.4f}")
    print("\n(* default, R reference)")


def plot(rows, sim, dust, path):
    plt = pyplot()
    fig, axes = plt.subplots(2, 4, figsize=(22, 10))
    spacing, floor, rerun = sim["spacing_m"], sim["chaos_floor"], dust["reference_rerun"]
    sim_curves = (("elastic position RMS / spacing", lambda r: r["error"] / spacing, None),
                  ("broken-bond curve L1", lambda r: r["errors"]["broken_bonds_l1"], floor["broken_bonds_l1"]),
                  ("fragment sizes W1 (log10)", lambda r: r["errors"]["fragment_w1_log10"],
                   floor["fragment_w1_log10"]),
                  ("debris mass rel.", lambda r: r["errors"]["debris_mass_rel"], floor["debris_mass_rel"]),
                  ("dust mass rel.", lambda r: r["errors"]["dust_mass_rel"], floor["dust_mass_rel"]),
                  ("ball centre / spacing", lambda r: r["errors"]["ball_m"] / spacing, floor["ball_m"] / spacing))
    dust_curves = (("mass per coarsest cell L1 / mass", lambda r: r["mass_l1"], rerun["mass_l1"]),
                   ("density L1 on the reference's cells / mass", lambda r: r["density_l1"], rerun["density_l1"]),
                   ("divergence residual", lambda r: r["residual"], None))
    image = (("image RMSE", lambda r: r["error"], None),)
    # one series per law and pair (a series skips the rows it returns 0 for)
    contacts = tuple((f"{law} {pair}", lambda r, key=(law, pair): r["error"] if (r["law"], r["pair"]) == key else 0.0,
                      None) for law in ("linear", "hertz") for pair in ("sphere-ground", "sphere-sphere"))
    panels = (("dt_safety", "simulation: dt_safety (substep)", sim_curves),
              ("sleep_speed", "simulation: sleep speed, m/s (0: off)", sim_curves),
              ("stiffness_scale", "simulation: stiffness scale (model change)", sim_curves),
              ("dust_resolution", "dust: grid resolution", dust_curves),
              ("pressure_iterations", "dust: pressure iterations", dust_curves),
              ("hull_samples", "rendering: hull samples per diagonal", image),
              ("slices", "rendering: slice count", image),
              ("contact_dt", "contacts: restitution error vs substep / the solver's own", contacts))
    default_bound = next((r.get("bound") for r in rows if r["knob"] == "dt_safety" and r["default"]), None)
    for ax, (knob, title, curves) in zip(axes.ravel(), panels):
        sweep = sorted((r for r in rows if r["knob"] == knob and not r["reference"]), key=lambda r: r["ms"])
        for k, (label, value, floor_value) in enumerate(curves):
            colour = f"C{k}"
            points = [(r["ms"], value(r), r) for r in sweep if value(r) > 0]
            if not points:
                continue
            ax.loglog([p[0] for p in points], [p[1] for p in points], "o-", color=colour, label=label, ms=4)
            for x, y, r in points:
                tag = f"{r['value']:.3g}" + (f" {r['bound']}" if r.get("bound", default_bound) != default_bound else "")
                ax.annotate(tag, (x, y), fontsize=6, xytext=(3, 2), textcoords="offset points")
                if r["default"]:
                    ax.plot([x], [y], "*", color=colour, ms=14, mec="k")
            if floor_value and floor_value > 0 and knob != "pressure_iterations":
                ax.axhline(floor_value, color=colour, ls=":", lw=1)
        times = [r["ms"] for r in sweep]
        if max(times) < 1.5 * min(times):   # a narrow range: a log axis would only label its minor ticks
            ax.set_xscale("linear")
        d = next(r for r in sweep if r["default"])
        ax.axvline(d["ms"], color="0.5", lw=0.8, ls="--")
        ax.annotate(f"default {d['value']:g}", (d["ms"], 1.0), xycoords=("data", "axes fraction"), fontsize=8,
                    xytext=(3, -12), textcoords="offset points")
        xlabel = {"hull_samples": "ms per render", "slices": "ms per render", "contact_dt": "ms per contact"}
        ax.set(title=title, xlabel=xlabel.get(knob, "ms per frame"),
               ylabel="error against the reference")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=6.5, loc="best", framealpha=0.6)
    save_figure(fig, path, "time against error (dotted: the floor, a 0.1 mm nudge of the ball after fracture, "
                "a rerun of the dust reference; star: the default)", title_size=10)
