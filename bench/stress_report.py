"""The table and plot of `bench stress`, from its results document (bench/stress.py writes it;
bench/report.py says the format); the method's figures come from the document itself."""
import numpy as np

from bench.report import fmt
from bench.report import print_header, pyplot, save_figure


def print_tables(doc) -> None:
    rows, method = doc["rows"], doc["method"]
    box, spacing = method["stable_box_m"], method["stable_spacing_m"]
    energy_margin = method["energy_margin"]
    print(f"stress benchmark on {doc['machine']} ({doc['arch']}), {doc['when']}, revision {doc['revision']}")
    stable = [r for r in rows if r["section"] == "stable_dt"]
    if stable:
        r0 = stable[0]
        print(f"\nStable dt of the bonded network: {r0['elements']} elements, {r0['bonds']} bonds (jittered box "
              f"{box[0]} x {box[1]} x {box[2]} m at {spacing} m), bonds unbreakable, gravity and ground off; "
              f"stable = E within {method['stable_growth']:g}x of E(0) over {method['trial_substeps']} substeps")
        header = (f"{'case':<22} {'E/rho m2/s2':>11} {'zeta':>5} {'k_s/k_n':>7} {'dt_limit s':>10} "
                  f"{'measured s':>10} {'meas/limit':>10} {'meas/dt_max':>11} {'safe':>5} {'<=2x':>5} "
                  f"{'confirm':>7} {'meas/spectral':>13} {'ms/substep [min, max]':>22}")
        print_header(header)
        for r in stable:
            lo, hi = r["ms_spread"]
            timing = f"{r['ms']:.3f} [{lo:.3f}, {hi:.3f}]"
            print(f"{r['case']:<22} {r['youngs_modulus'] / r['density']:>11.4g} {r['bond_damping_ratio']:>5.2g} "
                  f"{r['shear_ratio']:>7.3g} {r['dt_limit']:>10.4g} {r['dt_measured']:>10.4g} "
                  f"{r['measured_over_limit']:>10.3f} {r['measured_over_dt_max']:>11.3f} "
                  f"{'yes' if r['safe'] else 'NO':>5} {'yes' if r['within_2x'] else 'NO':>5} "
                  f"{str(r['confirmed_4x_longer_at_0.99']):>7} {r['measured_over_spectral']:>13.4f} {timing:>22}")
        print("meas/limit: bracket width 0.1 %; confirm: stable for 4x the substeps at 0.99 of the measured dt; "
              "meas/spectral: against the spectral bound (solver.step_bound = \"spectral\", the exact linear limit).")
    if doc.get("energy_errors"):
        print(f"\nEnergy error of a step near the limit (undamped, largest |E/E0 - 1| over "
              f"{doc['energy_errors'][0]['substeps']:,} substeps)")
        print_header(f"{'step_bound':<12} {'dt_safety':>9} {'box dt s':>10} {'box':>8} {'lattice dt s':>12} {'lattice':>8}")
        for r in doc["energy_errors"]:
            print(f"{r['step_bound']:<12} {r['dt_safety']:>9g} {r['box_dt']:>10.4g} {r['box_energy_error']:>8.3%} "
                  f"{r['lattice_dt']:>12.4g} {r['lattice_energy_error']:>8.3%}")
    contact = [r for r in rows if r["section"] == "contact_dt"]
    if contact:
        print(f"\nStable dt of contacts (unbonded r = 5 cm spheres of the wall's material dropped on the ground; "
              f"stable = E within {energy_margin:.0%} of E(0))")
        header = (f"{'case':<30} {'zeta_c':>6} {'dt_limit s':>10} {'meas/limit':>10} {'[lo, hi]':>16} "
                  f"{'meas/dt_max':>11} {'E ratio at dt_max':>17} {'ms/substep':>10}")
        print_header(header)
        for r in contact:
            lo, hi = r["measured_over_limit_bracket"]
            print(f"{r['case']:<30} {r['contact_damping_ratio']:>6.3f} {r['dt_limit']:>10.4g} "
                  f"{r['measured_over_limit']:>10.3f} {f'[{lo:.3f}, {hi:.3f}]':>16} {r['measured_over_dt_max']:>11.3f} "
                  f"{r['energy_ratio_at_dt_max']:>17.4g} {r['ms']:>10.3f}")
    violent = [r for r in rows if r["section"] == "violent"]
    if violent:
        print(f"\nViolent inputs (bounded: E(t) <= {1 + energy_margin:g} E(0) and finite; or stopped with a "
              f"clear error)")
        header = (f"{'case':<40} {'outcome':<20} {'pass':>4} {'frames':>6} {'substeps':>8} "
                  f"{'ms/frame [min, max]':>24} {'max E/E0':>10} {'notes'}")
        print_header(header)
        for r in violent:
            spread_ms = r.get("ms_spread")
            ms = (f"{fmt(r['ms'], '.0f')} [{fmt(spread_ms[0], '.0f')}, {fmt(spread_ms[1], '.0f')}]"
                  if spread_ms else fmt(r.get("ms"), ".0f"))
            ratio = fmt(r["error"] + 1.0, ".4g") if r.get("error") is not None and r["knob"] == "violent input" else "-"
            print(f"{r['case'][:40]:<40} {r.get('outcome', '-')[:20]:<20} {'yes' if r.get('passes') else 'NO':>4} "
                  f"{r.get('frames_run', '-'):>6} {str(r.get('substeps_per_frame') or '-'):>8} {ms:>24} {ratio:>10} "
                  f"{violent_notes(r)}")
        print("ms/frame: median over the frames, [min, max]; the max is the first frame (kernels compiled or "
              "loaded from the offline cache). A zero-thickness row's ms is the whole CLI run.")
    soak_rows = [r for r in rows if r["section"] == "soak"]
    for r in soak_rows:
        print(f"\nSoak: {r['frames_done']} frames of {r['scene']} ({r['elements']} elements, {r['bonds']} bonds, "
              f"dust {'on' if r['dust'] else 'off'}) at {r['substeps_per_frame_cap']} substeps per frame "
              f"(a full 1/30 s frame is {r['substeps_per_full_frame']}: slow motion, {r['simulated_s']:.2f} s "
              f"simulated), after a {r['warmup_frames']}-frame warm-up; a ball every {r['throw_every']} frames "
              f"({r['throws']} throws), reset every {r['reset_every']} ({r['resets']} resets)")
        print(f"  took {r['wall_s']:.0f} s ({r['ms']:.1f} ms per frame median, [{r['ms_spread'][0]:.1f}, "
              f"{r['ms_spread'][1]:.1f}]); RSS {r['rss_start_mb']:.1f} MB after warm-up -> {r['rss_end_mb']:.1f} MB "
              f"at the end (growth {r['rss_growth_mb']:+.2f} MB, max {r['rss_max_mb']:.1f} MB, fitted slope "
              f"{r['rss_slope_mb_per_1000_frames']:+.3f} MB per 1000 frames); {r['outcome']}; energy at most "
              f"{r['max_energy_over_budget']:.3f} x the budget (wall at rest + balls thrown since the reset); "
              f"passes {r['passes']}; state finite "
              f"{r['state_finite']}, dust finite {r['dust_finite']}; most bonds broken in a cycle "
              f"{r['max_bonds_broken']}, most debris {r['max_debris_alive']}")
    for failure in doc["failures"]:
        print(f"failed: {failure}")


def violent_notes(r) -> str:
    notes = []
    if "hit" in r:
        notes.append(f"ball {r['ball_speed_in']:.0f}->{r['ball_speed_out']:.0f} m/s, hit {r['hit']}, "
                     f"through {r['passed_through']}, tunnelled silently {r['tunnelled_silently']}, "
                     f"max element speed {r['element_speed_max']:.3g} m/s")
    if "debris_capacity" in r:
        notes.append(f"debris {r['debris_alive']}/{r['debris_capacity']}, overflow {r['debris_overflow']}, "
                     f"mass balance error {r['mass_balance_error']:.2e}")
    for name in ("cell_capacity", "neighbor_capacity"):
        if name in r:
            notes.append(f"{name} {r[name]}: grid_overflow {r['grid_overflow']}, bonds broken {r['bonds_broken']}")
    if "log_count" in r:
        notes.append(f"log {r['log_entries']} entries of {r['log_count']} breaks (broken {r['bonds_broken']})")
    if "victim" in r:
        notes.append(f"NaN into element {r['victim']} before frame {r['injected_at_frame']}: stopped in frame "
                     f"{r['detected_at_frame']}, names it {r['names_victim']}, "
                     f"{r['elements_nonfinite_when_stopped']} elements non-finite then")
    if "dt_factor" in r:
        notes.append(f"dt {r['dt_factor']:g} x dt_limit: stopped in frame {r['detected_at_frame']}; frames "
                     f"ending above 2x E(0): {r['frames_energy_above_2x_before_stop']}; bonds broken "
                     f"{r['bonds_broken']}; max element speed {r['element_speed_max']:.3g} m/s")
    if "bond_damping_ratio" in r and "dt_factor" not in r:
        notes.append(f"zeta {r['bond_damping_ratio']:g} at dt = {r['dt'] / r['dt_limit']:.2f} dt_limit: "
                     f"{r['bonds_broken']} bonds broken with no load")
    if "element_speed_max_end" in r and "hit" not in r:
        notes.append(f"max element speed at the end {r['element_speed_max_end']:.3g} m/s")
    if r.get("message") and "victim" not in r:
        notes.append(f"'{r['message'][:110]}'")
    elif r.get("message"):
        notes.append(f"'{r['message'][:80]}'")
    return "; ".join(notes)


def plot(doc, path) -> None:
    plt = pyplot()
    rows, energy_margin = doc["rows"], doc["method"]["energy_margin"]
    fig, axes = plt.subplots(2, 2, figsize=(14, 9))
    ax = axes[0][0]
    stable = [r for r in rows if r["section"] == "stable_dt"]
    contact = [r for r in rows if r["section"] == "contact_dt"]
    both = stable + contact
    if both:
        y = np.arange(len(both))
        ax.barh(y, [r["measured_over_limit"] for r in both], color=["tab:blue"] * len(stable) + ["tab:orange"] * len(contact),
                label="measured largest stable dt / dt_limit")
        ax.axvline(1.0, color="tab:red", lw=1, label="solver's dt_limit")
        ax.axvline(2.0, color="tab:red", lw=1, ls="--", label="2x dt_limit")
        dt_safety = stable[0]["dt_safety"] if stable else 0.8
        ax.axvline(dt_safety, color="tab:green", lw=1, ls=":", label=f"dt_max ({dt_safety:g} dt_limit)")
        ax.set_yticks(y)
        ax.set_yticklabels([r["case"] for r in both], fontsize=7)
        ax.invert_yaxis()
        ax.set_xscale("log")
        ax.set_xlim(0.08, 16.0)  # room on the right for the legend
        ax.set_xlabel("dt / dt_limit")
        ax.set_title("stable dt: measured vs the solver's bound (blue: bonded box, orange: contacts)", fontsize=9)
        ax.legend(fontsize=6.5, loc="lower right")
        ax.grid(True, axis="x", which="both", alpha=0.3)
    ax = axes[0][1]
    violent = [r for r in rows if r["section"] == "violent" and r["knob"] == "violent input" and r.get("error") is not None]
    if violent:
        y = np.arange(len(violent))
        ratios = [max(r["error"] + 1.0, 1e-3) for r in violent]
        colours = {"bounded": "tab:green", "stopped": "tab:blue", "energy grew": "tab:red"}
        ax.barh(y, ratios, color=[colours.get(r["outcome"], "k") for r in violent])
        ax.axvline(1.0 + energy_margin, color="tab:red", lw=1, ls="--", label=f"{1 + energy_margin:g} E(0)")
        ax.set_yticks(y)
        ax.set_yticklabels([f"{r['case']} ({r['outcome']})" for r in violent], fontsize=7)
        ax.invert_yaxis()
        ax.set_xscale("log")
        ax.set_xlabel("max E(t) / E(0) over the run (up to the stop)")
        ax.set_title("violent inputs: green bounded, blue stopped with an error, red energy grew", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(True, axis="x", which="both", alpha=0.3)
    samples = doc.get("soak_samples")
    soak_row = next((r for r in rows if r["section"] == "soak"), None)
    ax, ax2 = axes[1][0], axes[1][1]
    if samples and samples["frame"]:
        ax.plot(samples["frame"], samples["rss_mb"], color="tab:purple")
        ax.set_xlabel("soak frame")
        ax.set_ylabel("resident memory (VmRSS), MB")
        ax.set_title(f"soak: {soak_row['frames_done']} frames of {soak_row['scene']}, {soak_row['substeps_per_frame_cap']} "
                     f"substeps/frame, growth {soak_row['rss_growth_mb']:+.2f} MB", fontsize=9)
        ax.grid(True, alpha=0.3)
        ratio = np.asarray(samples["energy"]) / np.asarray(samples["energy_budget"])
        ax2.plot(samples["frame"], ratio, color="tab:gray", lw=0.8, label="E / budget")
        ax2.axhline(1.0 + energy_margin, color="tab:red", lw=1, ls="--")
        ax2.set_xlabel("soak frame")
        ax2.set_ylabel("E / (wall at rest + balls thrown since the reset)")
        twin = ax2.twinx()
        twin.plot(samples["frame"], samples["bonds_broken"], color="tab:blue", alpha=0.45, lw=0.8, label="bonds broken")
        twin.set_ylabel("bonds broken in the current cycle")
        ax2.set_title(f"soak: E / budget (grey; red: {1 + energy_margin:g}), bonds broken (blue, right); "
                      f"reset every {soak_row['reset_every']} frames", fontsize=9)
        ax2.grid(True, alpha=0.3)
    save_figure(fig, path, f"bench stress: {doc['machine']} ({doc['arch']}), {doc['when']}")
