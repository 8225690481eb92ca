"""The written report: a Markdown template filled with numbers from the analysis outputs.

Every number in the report comes from the CSV tables the analysis rules wrote; the
template (``report/template.md``) holds the prose that does not depend on the data and
``$placeholders`` for everything that does. Sentences that state a finding are built here
from the numbers, so they change when the data change.

The report has one section per sweep, in the order of the kinds in
:data:`sphlab.study.KINDS` (then as in the config): the section template of a kind is
``report/sections/<kind>.md`` and its numbers come from ``SECTIONS[kind]``, a function of
the sweep's tables. Two sweeps of one kind get two sections.
"""

from __future__ import annotations

import math
import re
import string
from pathlib import Path

import numpy as np
import pandas as pd

from sphlab.analysis import (
    BENJAMIN_FROUDE,
    RESOLVED_SPACINGS,
    column_label,
    one_value,
    predicted_kappa_limit,
    predicted_mu_limit,
)
from sphlab.io import write_atomically
from sphlab.provenance import target_text
from sphlab.study import (
    DIMENSIONLESS,
    KINDS,
    SNAPSHOTS,
    options_of,
    ordered_sweeps,
    point_label,
    points,
)


def _fmt(x, digits=3):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    if isinstance(x, int | np.integer):
        return f"{int(x)}"
    try:
        v = float(x)
    except (TypeError, ValueError):  # a grid value that is not a number ("[0, -5]")
        return str(x)
    short = f"{v:.{digits}g}"
    if v.is_integer() and abs(v) < 1e5 and float(short) == v:  # 1000, not 1e+03
        return f"{int(v)}"
    return short


def _from_to(what: str, a, b, unit: str = "", missing: str | None = None) -> str:
    """'changes <what> from a to b <unit>', or 'leaves <what> at a <unit>' when the two
    agree to the digits shown; with neither value, ``missing`` (default 'gives no value
    of <what> at either end'), and with one, says which one is missing."""
    u = f" {unit}" if unit else ""
    fa, fb = _fmt(a), _fmt(b)
    if fa == fb == "n/a":
        return missing or f"gives no value of {what} at either end"
    if "n/a" in (fa, fb):
        return (f"gives {what} at one end only ({fb if fa == 'n/a' else fa}{u} at the "
                f"{'second' if fa == 'n/a' else 'first'}, none at the other)")
    if fa == fb:
        return f"leaves {what} at {fa}{u}"
    return f"changes {what} from {fa} to {fb}{u}"


# the time of a run's last saved frame (summary column t_end): t_end for a stable run,
# the time it stopped for an unstable one; tables call it t_stop
T_STOP = "t_stop (s)"
T_STOP_NOTE = ("t_stop is the time of a run's last saved frame: t_end for a run that ran "
               "to the end, the time it stopped at for an unstable one.")


def _md_table(df: pd.DataFrame, digits=3) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, row in df.iterrows():
        cells = [v if isinstance(v, str) else _fmt(v, digits) for v in row.tolist()]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _values(series) -> str:
    """'{a, b, c}': the distinct values, numbers in order, then any others as written."""
    vals = sorted(set(series), key=lambda v: (isinstance(v, str), str(v) if isinstance(
        v, str) else float(v)))
    return "{" + ", ".join(_fmt(v) for v in vals) + "}"


def _stability_text(km: pd.DataFrame) -> dict:
    h, dt = one_value(km, "h"), one_value(km, "dt")
    k_lim = predicted_kappa_limit(h, dt)
    mu_lim = predicted_mu_limit(h, dt)
    bad = km[km["status"] != "ok"]
    n_total, n_bad = len(km), len(bad)
    lines = [f"{n_bad} of the {plural(n_total, 'run')} of the kappa x mu sweep became unstable."]
    for kind, grp in bad.groupby("fail_kind"):
        t_fail = grp["fail_step"] * grp["dt"]
        lines.append(f"Reason `{kind}`: {plural(len(grp), 'run')}, at kappa in {_values(grp['kappa'])} "
                     f"and mu in {_values(grp['mu'])}, failing after {_fmt(t_fail.min())} to "
                     f"{_fmt(t_fail.max())} s.")
    beyond_c = km[km["kappa"] > k_lim]
    beyond_mu = km[km["mu"] > mu_lim]
    for name, grp, lim in (("the sound-speed limit c dt / h = 1 (kappa > "
                            f"{_fmt(k_lim)})", beyond_c, k_lim),
                           (f"the viscous limit 10 mu dt / (rho0 h^2) = 1 (mu > {_fmt(mu_lim)})",
                            beyond_mu, mu_lim)):
        if len(grp):
            n_fail = int((grp["status"] != "ok").sum())
            steps = grp.loc[grp["status"] != "ok", "fail_step"]
            lines.append(f"Beyond {name}: {n_fail} of {plural(len(grp), 'run')} failed"
                         + (f", within {int(steps.max())} steps" if len(steps) else "") + ".")
    inside = km[(km["kappa"] <= k_lim) & (km["mu"] <= mu_lim)]
    if len(inside):
        n_fail = int((inside["status"] != "ok").sum())
        lines.append(f"Inside both limits {n_fail} of {plural(len(inside), 'run')} failed.")
    dens = bad[bad["fail_kind"] == "density"]
    ok_runs = km[km["status"] == "ok"]
    if len(dens) and len(ok_runs):
        c = math.sqrt(float(dens["kappa"].max()))
        lines.append(
            f"The `density` failures are runs whose fluid is too soft for the flow: at kappa = "
            f"{_fmt(dens['kappa'].max())} the sound speed sqrt(kappa) = {_fmt(c)} m/s is "
            f"comparable to the front speed of the stable runs ({_fmt(ok_runs['front_speed'].min())}"
            f" to {_fmt(ok_runs['front_speed'].max())} m/s), so the surge compresses particles "
            f"beyond the density limit.")
    gain = ok_runs[ok_runs["energy_ratio_end"] > 1.0]
    if len(gain):
        lines.append(
            f"{len(gain)} of the {plural(len(ok_runs), 'run')} that finished end with more total "
            f"energy (kinetic + potential in g + the internal energy of the compression, the "
            f"energy check's E) than they started with (E(t_end)/E(0) up to "
            f"{_fmt(gain['energy_ratio_end'].max())}, at kappa in {_values(gain['kappa'])}, mu "
            f"in {_values(gain['mu'])}): energy is gained below the instability threshold too.")
    per_mu = []
    for mu, grp in km.groupby("mu"):
        ok = grp.loc[grp["status"] == "ok", "kappa"]
        failed = grp.loc[grp["status"] != "ok", "kappa"]
        per_mu.append({"mu": mu, "stable kappa": _values(ok) if len(ok) else "none",
                       "unstable kappa": _values(failed) if len(failed) else "none"})
    return {"stability_sentences": " ".join(lines), "kappa_limit": _fmt(k_lim),
            "mu_limit": _fmt(mu_lim),
            "stability_by_mu": _md_table(pd.DataFrame(per_mu)), "sweep_h": _fmt(h),
            "sweep_dt": _fmt(dt),
            "sweep_N": str(int(km["N"].iloc[0])) if "N" in km else "n/a",
            "h_factor": _fmt(h / float(km["spacing"].iloc[0])) if "spacing" in km else "n/a"}


# what the behaviour sentences say when neither run of a comparison has a front speed
NO_FRONT_SPEED = ("has no fitted front speed at either end (fewer than 3 frames with the "
                  "front between 1.25 a and 90 % of the box)")


def _behaviour_text(km: pd.DataFrame, mu_slice: float, kappa_slice: float) -> dict:
    mus = np.array(sorted(km["mu"].unique()))
    kaps = np.array(sorted(km["kappa"].unique()))
    mu0 = mus[np.argmin(np.abs(mus - mu_slice))]
    k0 = kaps[np.argmin(np.abs(kaps - kappa_slice))]
    by_k = km[km["mu"] == mu0].sort_values("kappa")[
        ["kappa", "status", "front_speed", "max_compression", "energy_ratio_end"]]
    by_mu = km[km["kappa"] == k0].sort_values("mu")[
        ["mu", "status", "front_speed", "max_compression", "energy_ratio_end"]]
    ok_k = by_k[by_k["status"] == "ok"]
    sentences = []
    if len(ok_k) >= 2:
        lo, hi = ok_k.iloc[0], ok_k.iloc[-1]
        sentences.append(
            f"At mu = {_fmt(mu0)}, raising kappa from {_fmt(lo['kappa'])} to "
            f"{_fmt(hi['kappa'])} "
            + _from_to("the largest density deviation max |rho/rho0 - 1|", lo["max_compression"],
                       hi["max_compression"])
            + " and " + _from_to("the front speed", lo["front_speed"], hi["front_speed"], "m/s",
                                 NO_FRONT_SPEED)
            + ".")
    ok_mu = by_mu[by_mu["status"] == "ok"]
    if len(ok_mu) >= 2:
        lo, hi = ok_mu.iloc[0], ok_mu.iloc[-1]
        sentences.append(
            f"At kappa = {_fmt(k0)}, raising mu from {_fmt(lo['mu'])} to {_fmt(hi['mu'])} "
            + _from_to("the energy left at the end, E(t_end)/E(0),", lo["energy_ratio_end"],
                       hi["energy_ratio_end"])
            + " and " + _from_to("the front speed", lo["front_speed"], hi["front_speed"], "m/s",
                                 NO_FRONT_SPEED)
            + ".")
    full_mu = km[km["kappa"] == k0].sort_values("mu")
    if len(ok_mu) >= 2:
        mu_effect = ("What mu does to the flow in this sweep is the change above, from "
                     f"{plural(len(ok_mu), 'stable run')} at kappa = {_fmt(k0)}.")
    else:
        failed = full_mu[full_mu["status"] != "ok"]
        said = "; ".join(
            f"mu = {_fmt(r['mu'])}: unstable (`{r['fail_kind']}`) after "
            f"{_fmt(r['fail_step'] * r['dt'])} s, E/E(0) = {_fmt(r['energy_ratio_end'])} at "
            "its last frame" for _, r in failed.iterrows())
        mu_effect = (f"At kappa = {_fmt(k0)}, {len(ok_mu)} of the "
                     f"{plural(len(full_mu), 'run')} over mu ran to the end"
                     + (f" (mu = {_fmt(ok_mu['mu'].iloc[0])})" if len(ok_mu) == 1 else "")
                     + ", so this sweep does not show how mu changes a stable flow"
                     + (f" ({said})." if said else "."))
    rename = {"front_speed": "front speed (m/s)", "max_compression": "max abs(rho/rho0 - 1)",
              "energy_ratio_end": "E(t_end)/E(0)"}
    return {"behaviour_sentences": " ".join(sentences), "mu_effect": mu_effect,
            "table_by_kappa": _md_table(by_k.rename(columns=rename)),
            "table_by_mu": _md_table(by_mu.rename(columns=rename)),
            "slice_mu": _fmt(mu0), "slice_kappa": _fmt(k0)}


# how a sentence names the flow of a scenario ("By the end of the run <subject> has ...")
SCENARIO_SUBJECTS = {
    "dam_break": "the dam break",
    "circle": "the sloshing in the circle",
    "balloon": "the balloon and its pool",
    "jet": "the jet and its pool",
    "tunnel": "the tunnel flow",
}


def _subject(scenario: str | None) -> str:
    """The flow of a sweep's scenario, for a sentence: 'the dam break', 'the sloshing in
    the circle (scenario `circle`)'; 'each run' when the scenario is not known."""
    if not scenario:
        return "each run"
    said = SCENARIO_SUBJECTS.get(scenario)
    if scenario == "dam_break":
        return said
    return f"{said} (scenario `{scenario}`)" if said else f"the `{scenario}` flow"


def _beta_text(bt: pd.DataFrame, scenario: str | None = "dam_break") -> dict:
    cols = ["beta", "status", "energy_ratio_end", "energy_ratio_max", "t_energy_max"]
    t = bt.sort_values("beta")[[c for c in cols if c in bt]].copy()
    t["energy lost"] = 1 - t["energy_ratio_end"]
    ok = t[t["status"] == "ok"]
    def change(r):
        lost = float(r["energy lost"])
        verb = "lost" if lost >= 0 else "gained"
        return f"{verb} {_fmt(abs(lost))} of its total energy at beta = {_fmt(r['beta'])}"

    text = ""
    if len(ok):
        text = (f"By the end of the run {_subject(scenario)} has "
                + " and ".join(change(r) for _, r in ok.iloc[[0, -1]].drop_duplicates(
                    subset="beta").iterrows()) + ".")
    grew = ok[ok["energy_ratio_end"] > 1.0]
    if len(grew):
        where = ", ".join(f"beta = {_fmt(r['beta'])} (E(t_end)/E(0) = "
                          f"{_fmt(r['energy_ratio_end'])})" for _, r in grew.iterrows())
        text += (f" At {where} the total energy grew: a negative 'energy lost'. "
                 "Walls with beta <= 1 can only take energy out, so where the energy grows "
                 "this sweep measures the scheme's lack of energy conservation, not the "
                 "damping at the walls.")
    if "energy_ratio_max" in ok and len(ok) and ok["energy_ratio_max"].max() > 1.0:
        peaks = ", ".join(f"{_fmt(r['energy_ratio_max'])} x E(0) at t = "
                          f"{_fmt(r['t_energy_max'])} s (beta = {_fmt(r['beta'])})"
                          for _, r in ok.iterrows())
        text += f" The largest total energy during each stable run: {peaks}."
        growth = float(ok["energy_ratio_max"].max() - 1.0)
        spread = float(np.ptp(ok["energy_ratio_end"])) if len(ok) > 1 else 0.0
        if len(ok) > 1 and growth > spread:
            text += (f" That growth ({_fmt(growth)} of E(0)) is larger than the spread of "
                     f"E(t_end)/E(0) between the betas ({_fmt(spread)}), so it swamps any "
                     "difference the walls make.")
    rename = {"energy_ratio_end": "E(t_end)/E(0)", "energy_ratio_max": "max E(t)/E(0)",
              "t_energy_max": "t of max E (s)"}
    return {"beta_sentences": text, "table_beta": _md_table(t.rename(columns=rename))}


# Reference values typed into the code: the report names each with its source where it
# uses it, and the header lists them (sphlab.report.typed_in_text).
VALIDATION_GOALS = {"Z": 0.10, "H": 0.05}
GOALS_SOURCE = ("the project's own goals for this verification, set with the study, not "
                "values from Martin & Moyce or another publication")


def typed_in_text(gate_shift=None) -> str:
    """What the report's numbers rest on besides the records: the reference values."""
    parts = [f"the validation goals RMS Z <= {_fmt(VALIDATION_GOALS['Z'])} and RMS H <= "
             f"{_fmt(VALIDATION_GOALS['H'])} ({GOALS_SOURCE})",
             f"Benjamin's (1968) Froude number {_fmt(BENJAMIN_FROUDE)} of an energy-conserving "
             "gravity current"]
    if gate_shift is not None and math.isfinite(float(gate_shift)):
        parts.append(f"the gate shift {_fmt(gate_shift)} in T (`experiment.gate_shift_T` of "
                     "the study config)")
    return ("The reference values typed into the code or the study config are "
            + "; ".join(parts) + "; the parameters of each definition are stated with it.")


# the front definitions of the validation's sensitivity (columns of validation.csv)
FRONT_COLUMNS = (("rms_Z_raw_front_cells_1_5", "cells of 1.5 spacings"),
                 ("rms_Z_raw_front", "cells of 2 spacings (declared)"),
                 ("rms_Z_raw_front_cells_3", "cells of 3 spacings"),
                 ("rms_Z_raw_front_particles", "foremost particle + s/2"))


def _met(value, goal) -> str:
    if not np.isfinite(value):
        return "not assessed (no value)"
    return "met" if value <= goal else "not met"


def _validation_text(val: pd.DataFrame) -> dict:
    cols = ["N", "status", "rms_Z_raw", "rms_Z_shifted", "rms_H_raw", "rms_H_shifted",
            "n_Z_raw", "n_Z_shifted", "n_H_raw", "n_H_shifted"]
    full = val.sort_values("N")
    t = full[[c for c in cols if c in full]]
    finest = full.iloc[-1]
    goal_z, goal_h = VALIDATION_GOALS["Z"], VALIDATION_GOALS["H"]

    def n(col):
        return int(finest[col]) if col in finest and pd.notna(finest[col]) else "n/a"

    text = (
        f"At the finest resolution (N = {int(finest['N'])}) the RMS of Z_sim - Z_exp is "
        f"{_fmt(finest['rms_Z_raw'])} raw (over the {n('n_Z_raw')} points of Table 2 inside "
        f"the simulated time) and {_fmt(finest['rms_Z_shifted'])} with the gate shift "
        f"({n('n_Z_shifted')} points); the RMS of H_sim - H_exp is {_fmt(finest['rms_H_raw'])} "
        f"raw ({n('n_H_raw')} points of Table 6) and {_fmt(finest['rms_H_shifted'])} shifted "
        f"({n('n_H_shifted')} points). **Verdict**, on one declared measure, the raw "
        f"comparison (no gate shift) with the front and the height as cell edges of 2 "
        f"spacings: the goals RMS Z <= {_fmt(goal_z)} and RMS H <= {_fmt(goal_h)} "
        f"({GOALS_SOURCE}) are {_met(finest['rms_Z_raw'], goal_z)} for the front and "
        f"{_met(finest['rms_H_raw'], goal_h)} for the height. The shifted RMS is reported, "
        "not judged.")
    if "mean_Z_raw" in finest and pd.notna(finest["mean_Z_raw"]):
        ahead = finest["mean_Z_raw"] > 0
        text += (f" On average the simulated front is {'ahead of' if ahead else 'behind'} the "
                 f"experiment by {_fmt(abs(finest['mean_Z_raw']))} in Z (raw).")
    return {"validation_sentences": text, "table_validation": _md_table(t),
            **_front_sensitivity(full, goal_z), **_initial_state_text(full),
            "n_resolutions": str(len(t)),
            "column_a": _fmt(float(finest["a"])) if "a" in finest else "n/a",
            "validation_params": (f"kappa = {_fmt(finest['kappa'])} (sound speed "
                                  f"{_fmt(math.sqrt(finest['kappa']))} m/s), mu = "
                                  f"{_fmt(finest['mu'])}, beta = {_fmt(finest['beta'])}")
            if "kappa" in finest else "n/a",
            "resolutions": ", ".join(str(int(n)) for n in t["N"])}


def _front_sensitivity(full: pd.DataFrame, goal: float) -> dict:
    """RMS Z (raw) under each front definition, per resolution, and what it does to the
    verdict at the finest one."""
    present = [(c, label) for c, label in FRONT_COLUMNS if c in full]
    if len(present) < 2:
        return {"front_sensitivity": "", "table_front_sensitivity": ""}
    table = full[["N", *[c for c, _ in present]]].rename(
        columns={c: f"RMS Z, {label}" for c, label in present})
    finest = full.iloc[-1]
    values = {label: float(finest[c]) for c, label in present}
    lo = min(values, key=values.get)
    hi = max(values, key=values.get)
    n_met = sum(v <= goal for v in values.values())
    step = ""
    if {"spacing", "a"} <= set(finest.index):
        step = (f"A cell-edge front moves in steps of one cell: 2 spacings are "
                f"{_fmt(2 * finest['spacing'] / finest['a'])} in Z at N = {int(finest['N'])}. ")
    verdict = ("the verdict on the front is the same under every definition" if n_met in
               (0, len(values)) else
               f"the goal is met under {n_met} of the {len(values)} definitions, so at this "
               "resolution the verdict on the front depends on how the front is defined")
    text = (step + f"Measured with the same runs, the raw RMS Z at N = {int(finest['N'])} "
            f"ranges from {_fmt(values[lo])} ({lo}) to {_fmt(values[hi])} ({hi}): {verdict}.")
    return {"front_sensitivity": text, "table_front_sensitivity": _md_table(table)}


def _initial_state_text(full: pd.DataFrame) -> dict:
    """The state the column starts from, measured from the records' first frame."""
    need = {"rho_dev0_median", "hydrostatic_dev_floor", "column_top_rise", "H_max"}
    if not need <= set(full.columns):
        return {"initial_state": ""}
    finest = full.iloc[-1]
    dev, hyd = float(finest["rho_dev0_median"]), float(finest["hydrostatic_dev_floor"])
    if not (np.isfinite(dev) and np.isfinite(hyd)):
        return {"initial_state": ""}
    mean_value = float(finest["rho_dev0_mean"]) if "rho_dev0_mean" in finest else np.nan
    mean_text = "0 to round-off" if abs(mean_value) < 1e-9 else f"{mean_value:+.3g}"
    mean = (f" (the mass normalisation holds the mean at {mean_text}, "
            "so the particles below rho0, those with fewer neighbours at the free surface "
            "and the walls, are the minority)") if "rho_dev0_mean" in finest else ""
    rest = "the column starts more compressed than at rest" if dev > hyd else (
        "the column starts within the hydrostatic compression")
    rises = "; ".join(f"N = {int(r['N'])}: the top rises {_fmt(1000 * r['column_top_rise'])} mm "
                      f"by t = {_fmt(r['t_column_top_rise'])} s and H reaches "
                      f"{_fmt(r['H_max'])}" for _, r in full.iterrows()
                      if np.isfinite(r["column_top_rise"]))
    text = (f"**The start is not at rest.** In the first frame (t = 0) the median particle of "
            f"the column at N = {int(finest['N'])} has rho/rho0 - 1 = {dev:+.3g}{mean}, "
            f"{_fmt(dev / hyd)} x the largest compression hydrostatic equilibrium needs, "
            f"g h0 / kappa = {_fmt(hyd)} at the floor: {rest}. Released, it expands before it "
            f"collapses ({rises})"
            + ("; H above 1 is this expansion." if (full["H_max"] > 1).any() else "."))
    return {"initial_state": text}


def _circle_text(ct: pd.DataFrame | None) -> dict:
    if ct is None or ct.empty:
        return {"circle_sentences": "No circular-domain runs in this study.",
                "table_circle": ""}
    t = ct.sort_values("beta")[["beta", "N", "status", "energy_ratio_end", "max_radius"]]
    worst = float(ct["max_radius"].max())
    parts = [f"beta = {_fmt(r['beta'])}: E(t_end)/E(0) = {_fmt(r['energy_ratio_end'])}"
             for _, r in t.iterrows()]
    text = (f"{int((ct['status'] == 'ok').sum())} of {len(ct)} circular-domain runs ran to the "
            f"end; the largest distance of any particle from the centre in any saved frame is "
            f"{worst:.10f} m (R_max = {_fmt(ct['r_max'].iloc[0]) if 'r_max' in ct else 'n/a'} m)."
            f" Energy left at the end: " + "; ".join(parts) + ".")
    return {"circle_sentences": text,
            "table_circle": _md_table(t.rename(columns={"energy_ratio_end": "E(t_end)/E(0)",
                                                        "max_radius": "max radius (m)"}))}


def _open_text(rows: pd.DataFrame, fluxes: bool) -> dict:
    """One clause per run: status, particle counts, and with ``fluxes`` (open sides) the
    mass fluxes over the second half of the run."""
    parts = []
    for _, r in rows.iterrows():
        text = f"{r['sweep']} {r['point']}: {r['status']}"
        if pd.notna(r.get("n_active_max")):
            lo, hi = int(r["n_active_min"]), int(r["n_active_max"])
            text += f", {lo} particles throughout" if lo == hi else f", {lo} to {hi} particles"
            cap = r.get("n_capacity")
            if lo != hi and pd.notna(cap):
                text += (f" of {int(cap)} slots (`particles.max_particles`: the cap was "
                         + ("reached)" if hi >= int(cap) else "not reached)"))
        if fluxes and pd.notna(r.get("mass_in_rate")):
            text += (f", mass flux in {_fmt(r['mass_in_rate'])} and out "
                     f"{_fmt(r['mass_out_rate'])} kg m-1 s-1 over the second half "
                     f"(out/in = {_fmt(r['mass_out_rate'] / r['mass_in_rate'])})")
        parts.append(text)
    return {"open_sentences": ("; ".join(parts) + ".") if parts else "No such runs."}


def _key_name(spec, key: str) -> str:
    """The grid name of the parameter that sweeps config ``key``."""
    return next(n for n, g in spec["grid"].items() if g["key"] == key)


def _middle(values) -> float:
    vals = sorted(float(v) for v in values)
    return vals[len(vals) // 2]


def _section_validation(sw: dict) -> dict:
    return _validation_text(pd.read_csv(sw["validation"]))


def _section_stability(sw: dict) -> dict:
    km = pd.read_csv(sw["summary"])
    spec, opts = sw["spec"], options_of(sw["spec"])
    mu_name, kappa_name = _key_name(spec, "physics.mu"), _key_name(spec, "physics.kappa")
    mu_slice = opts["kappa_slice_mu"]
    kappa_slice = opts["mu_slice_kappa"]
    mu_slice = _middle(spec["grid"][mu_name]["values"]) if mu_slice is None else mu_slice
    kappa_slice = (_middle(spec["grid"][kappa_name]["values"]) if kappa_slice is None
                   else kappa_slice)
    return {**_stability_text(km), **_behaviour_text(km, mu_slice, kappa_slice)}


def _section_walls(sw: dict) -> dict:
    return _beta_text(pd.read_csv(sw["summary"]), sw.get("scenario"))


def _form_order(forms) -> list[str]:
    return sorted(set(forms), key=lambda d: (d != "seed", d))


def _mixing_cases(mx: pd.DataFrame, analyses: dict) -> pd.DataFrame:
    """The summary rows of a mixing sweep with, from the analyses, the failure reason, the
    density deviation of the first frame and the times (after t = 0) at which the mixing
    index is exactly 0 again after it had risen."""
    t = mx.copy()
    reasons, dev0, zero_again, first_rise = [], [], [], []
    for point in t["point"]:
        an = analyses.get(point)
        if an is None:
            reasons.append("")
            dev0.append(np.nan)
            zero_again.append(())
            first_rise.append(np.nan)
            continue
        reasons.append(str(an.attrs.get("unstable_reason", "")))
        dev0.append(float(an["max_compression"].values[0]))
        m, times = an["mixing"].values, an["time"].values
        risen = np.maximum.accumulate(np.nan_to_num(m) > 0)
        back = np.flatnonzero((m == 0) & np.concatenate([[False], risen[:-1]]))
        zero_again.append(tuple(float(times[i]) for i in back))
        above = np.flatnonzero(np.nan_to_num(m) > 0)
        first_rise.append(float(times[above[0]]) if above.size else np.nan)
    return t.assign(reason=reasons, dev0=dev0, mixing_zero_again=zero_again,
                    mixing_first_rise=first_rise)


def _ratio_text(r) -> str:
    return f"1:{_fmt(r)}"


def _deviation(fr) -> str:
    if not np.isfinite(fr):
        return "n/a"
    return f"{_fmt(fr)} ({100 * (fr - BENJAMIN_FROUDE) / BENJAMIN_FROUDE:+.0f} %)"


def _case_text(r) -> str:
    """'`seed` heavy on top 1:4' for sentences."""
    return f"`{r['density']}` {r['arrangement'] or r['layout']} {_ratio_text(r['rho_ratio'])}"


def _times_text(times) -> str:
    times = list(times)
    if len(times) == 1:
        return f"t = {_fmt(times[0])} s"
    return f"t = {_fmt(min(times))} to {_fmt(max(times))} s ({len(times)} frames)"


def _mixing_index_text(t: pd.DataFrame, spacing: float) -> str:
    """The mixing index at t = 0 and at the end, and what moves it, from the data."""
    cell = 4.0 * spacing
    start = t["mixing_start"].dropna()
    if not len(start):
        return ""
    if (start == 0).all():
        text = ("With the cells aligned with the interface the index is 0 at t = 0 in every "
                "case (separated layers).")
    else:
        text = (f"At t = 0 the index is {_fmt(start.min())} to {_fmt(start.max())} (the "
                "column `mixing_start`): read each case against its own start "
                "(`mixing_end` - `mixing_start`).")
    rise = t["mixing_first_rise"].dropna() if "mixing_first_rise" in t else pd.Series()
    if (start == 0).all() and len(rise):
        when = (f"{_fmt(rise.min())} s" if _fmt(rise.min()) == _fmt(rise.max())
                else f"{_fmt(rise.min())} to {_fmt(rise.max())} s (by case)")
        text += (f" It stays exactly 0 until t = {when}, "
                 "the first frame in which a cell holds both fluids.")
    change = (t["mixing_end"] - t["mixing_start"]).dropna()
    if len(change):
        hi = t.loc[change.idxmax()]
        text += (f" By the last frame it has changed by {_fmt(change.min())} to "
                 f"{_fmt(change.max())} (largest: {_case_text(hi)}, "
                 f"{_fmt(hi['mixing_start'])} -> {_fmt(hi['mixing_end'])}).")
    control = t[t["arrangement"] == "light on top"]
    if len(control) and len(change):
        text += (" In the stable control (light on top) it changes by " + ", ".join(
            f"{_fmt(r['mixing_end'] - r['mixing_start'])} (`{r['density']}`)"
            for _, r in control.iterrows()) + ".")
        unstable = t[t["arrangement"] == "heavy on top"]
        alike = []
        for _, r in unstable.iterrows():
            twin = control[(control["density"] == r["density"])
                           & np.isclose(control["rho_ratio"], r["rho_ratio"])]
            if len(twin) and (twin["mixing_end"] - twin["mixing_start"]).iloc[0] >= \
                    r["mixing_end"] - r["mixing_start"]:
                alike.append(f"`{r['density']}` {_ratio_text(r['rho_ratio'])}")
        if alike:
            text += (" Heavy on top rises no more than its stable control in "
                     + ", ".join(alike) + ": there the rise is no evidence of mixing.")
    again = t[t["mixing_zero_again"].map(len) > 0]
    for _, r in again.iterrows():
        text += (f" In {_case_text(r)} the index is exactly 0 again at "
                 f"{_times_text(r['mixing_zero_again'])}: in those frames every cell holds "
                 "particles of one fluid only, the interface lying along cell edges.")
    depth = t["fill_depth"].dropna()
    depth = float(depth.iloc[0]) / spacing if len(depth) else np.nan
    text += (f" The cells are 4 spacings ({_fmt(cell)} m) wide and the fill is "
             f"{_fmt(depth)} spacings deep, so a sharp interface that moves off the cell edges "
             "or tilts raises the index without any interpenetration: the index measures "
             "where the interface lies against the cells as well as mixing.")
    return text


def _rt_text(rt: pd.DataFrame, spacing: float) -> str:
    """Sentences on the Rayleigh-Taylor cases and the stable control, from the table."""
    if not len(rt):
        return "No Rayleigh-Taylor cases."
    resolved = RESOLVED_SPACINGS * spacing
    w0 = rt["mixing_zone_start"].dropna()
    parts = []
    if len(w0):
        parts.append(f"W(0) = {_fmt(w0.min())} m" if w0.min() == w0.max() else
                     f"W(0) = {_fmt(w0.min())} to {_fmt(w0.max())} m")
    unstable = rt[rt["arrangement"] == "heavy on top"]
    if len(unstable):
        grow = unstable["mixing_zone_max"]
        parts.append(f"heavy on top, W(t) - W(0) reaches at most {_fmt(grow.max())} m = "
                     f"{_fmt(grow.max() / spacing)} spacings")
        fitted = unstable[np.isfinite(unstable["rt_alpha"])]
        if len(fitted):
            parts.append("alpha is fitted in " + ", ".join(
                f"{_case_text(r)} (alpha = {_fmt(r['rt_alpha'])}"
                + (f", {int(r['n_fit_rt'])} frames)" if pd.notna(r["n_fit_rt"]) else ")")
                for _, r in fitted.iterrows()))
        if len(fitted) < len(unstable):
            # a case is fitted iff at least 3 of its frames resolve the zone (rt_growth)
            zone = (f"the zone (W - W(0) > {_fmt(RESOLVED_SPACINGS)} spacings = "
                    f"{_fmt(resolved)} m in at least 3 frames below H/2)")
            parts.append(f"the other cases do not resolve {zone}, so their alpha is not "
                         "resolved" if len(fitted) else
                         f"no case resolves {zone}: alpha not resolved")
    text = "; ".join(parts) + "." if parts else ""
    text = text[:1].upper() + text[1:]
    sep = rt[np.isfinite(rt["com_sep_change"])]
    for _, r in sep.iterrows():
        text += (f" {_case_text(r)}: the heavy fluid's centre of mass moves "
                 f"{_fmt(r['com_dy_heavy'])} m and the light one's {_fmt(r['com_dy_light'])} m, "
                 f"so the separation (starting at {_fmt(r['com_sep_start'])} m) changes by "
                 f"{_fmt(r['com_sep_change'])} m.")
    if len(sep) and len(unstable):
        text += (" Heavy on top, the separation starts positive: complete mixing would take "
                 "it to about 0 and a complete overturn to about minus its start value; a "
                 "settling of both layers together leaves it unchanged.")
    control = rt[rt["arrangement"] == "light on top"]
    if len(control):
        text += (" The stable control (light on top) shows what the lattice, the free surface "
                 "and the settling do without an unstable stratification: " + "; ".join(
                     f"{_case_text(r)}: W(t) - W(0) at most {_fmt(r['mixing_zone_max'])} m, "
                     f"separation change {_fmt(r['com_sep_change'])} m ({r['status']})"
                     for _, r in control.iterrows()) + ".")
        failed = control[control["status"] != "ok"]
        if len(failed):
            text += (" The control itself became unstable in " + ", ".join(
                f"`{r['density']}` (at t = {_fmt(r['t_end'])} s)" for _, r in failed.iterrows())
                     + ": under that formulation the control is no quiet baseline.")
        pairs = []
        for _, r in unstable.iterrows():
            twin = control[(control["density"] == r["density"])
                           & np.isclose(control["rho_ratio"], r["rho_ratio"])]
            if len(twin) and np.isfinite(r["mixing_zone_max"]):
                c = twin.iloc[0]
                more = r["mixing_zone_max"] > c["mixing_zone_max"]
                pairs.append(f"`{r['density']}` {_ratio_text(r['rho_ratio'])}: "
                             f"{_fmt(r['mixing_zone_max'])} m heavy on top against "
                             f"{_fmt(c['mixing_zone_max'])} m in the control, "
                             + ("larger" if more else "no larger"))
        if pairs:
            text += (" Growth of W against the control at the same ratio: " + "; ".join(pairs)
                     + ". Where heavy on top grows no more than its stable control, its growth "
                     "cannot be told apart from what the stable arrangement does.")
    else:
        text += " The sweep has no stable light-over-heavy control case."
    return text


# the density formulations (physics.density), as the mixing section describes them
FORMULATIONS = {
    "seed": "`seed`, Eq. 2, where rho_k sums the neighbours' masses",
    "number_density": "`number_density`, rho_k = m_k n_k with n_k the kernel-weighted "
                      "number density (Hu & Adams 2006), where only the neighbours' "
                      "positions enter",
}


def _formulation_text(forms: list[str]) -> dict:
    """What the mixing section says of the formulations the sweep ran: both, or one."""
    said = [FORMULATIONS.get(f, f"`{f}`") for f in forms]
    if len(forms) == 2 and set(forms) == set(FORMULATIONS):
        return {"formulation_text": "Each case runs under both density formulations "
                                    f"(`physics.density`): {said[0]}, and {said[1]}.",
                "interface_forms": "under each formulation",
                "interface_alt": "both formulations",
                "mechanism_heading": "How the seed method handles two rest densities, and why."}
    if len(forms) == 1:
        (form,) = forms
        return {"formulation_text": "Every case runs under one density formulation "
                                    f"(`physics.density`, the same in every run): {said[0]}.",
                "interface_forms": f"under `{form}`",
                "interface_alt": f"`{form}`",
                "mechanism_heading": (
                    "How the seed method handles two rest densities, and why."
                    if form == "seed" else
                    f"How two rest densities enter the density, and why `{form}` differs "
                    "from the seed's Eq. 2.")}
    return {"formulation_text": "The cases run under the density formulations "
                                f"(`physics.density`) {', '.join(said)}.",
            "interface_forms": "under each formulation",
            "interface_alt": ", ".join(f"`{f}`" for f in forms),
            "mechanism_heading": "How the density formulations handle two rest densities, "
                                 "and why."}


def _mixing_text(t: pd.DataFrame, interface_ratio: float, spacing: float = np.nan) -> dict:
    forms = _form_order(t["density"])
    n = len(t)
    # outcomes per formulation
    outcome = []
    for form in forms:
        g = t[t["density"] == form]
        bad = g[g["status"] != "ok"]
        outcome.append(f"`{form}`: {len(g) - len(bad)} of {len(g)} cases ran to the end")
    sentences = ["; ".join(outcome) + "."]
    bad = t[t["status"] != "ok"].sort_values(["density", "layout", "rho_ratio"])
    diverged = ["| formulation | layout | arrangement | ratio | t (s) | reason |",
                "|---|---|---|---|---|---|"]
    for _, r in bad.iterrows():
        diverged.append(f"| {r['density']} | {r['layout']} | {r['arrangement']} | "
                        f"{_ratio_text(r['rho_ratio'])} | {_fmt(r['t_end'])} | "
                        f"{r['reason'] or r['fail_kind']} |")
    diverged_table = "\n".join(diverged) if len(bad) else "None: every case ran to the end."
    # the mechanism at t = 0, in the unstable arrangement (heavy on top)
    first = t[(t["layout"] == "top_bottom") & (t["arrangement"] != "light on top")]
    mech = []
    if len(first):
        target = min(first["rho_ratio"].unique(), key=lambda r: abs(r - interface_ratio))
        for form in forms:
            row = first[(first["density"] == form) & (first["rho_ratio"] == target)]
            if len(row):
                mech.append(f"`{form}` {_fmt(row['dev0'].iloc[0])}")
        neutral = first[first["rho_ratio"] == 1.0]
        mech_text = (f"In the first frame (t = 0, the lattice at rest) of heavy over light at "
                     f"{_ratio_text(target)}, the largest |rho/rho0 - 1| is "
                     + " and ".join(mech))
        if len(neutral) and target != 1.0:
            mech_text += ("; without contrast (1:1) it is "
                          + " and ".join(f"`{f}` {_fmt(v)}" for f, v in
                                         zip(neutral["density"], neutral["dev0"])))
        mech_text += (" (free surface and walls included: the deficit of a particle "
                      "with fewer neighbours is part of "
                      + ("both)." if len(mech) > 1 else "it)."))
    else:
        mech_text = ""
    # lock exchange
    lock = t[t["layout"] == "side_by_side"].sort_values(["rho_ratio", "arrangement"])
    rows, trend = [], []
    for form in forms:
        g = lock[lock["density"] == form]
        for _, r in g.iterrows():
            rows.append({"formulation": form, "arrangement": r["arrangement"],
                         "ratio": _ratio_text(r["rho_ratio"]),
                         "status": r["status"], T_STOP: r["t_end"],
                         "U_heavy (m/s)": r["U_heavy"], "U_light (m/s)": r["U_light"],
                         "Fr_heavy (dev. from 1/2)": _deviation(r["froude_heavy"]),
                         "Fr_light (dev. from 1/2)": _deviation(r["froude_light"]),
                         "U_light/U_heavy": r["U_light"] / r["U_heavy"]
                         if r["U_heavy"] else np.nan,
                         "com separation change (m)": r["com_sep_change"]})
        both = g[np.isfinite(g["froude_heavy"]) & np.isfinite(g["froude_light"])]
        if len(both):
            parts = [f"{_ratio_text(r['rho_ratio'])}: U_light/U_heavy = "
                     f"{_fmt(r['U_light'] / r['U_heavy'])}" for _, r in both.iterrows()]
            trend.append(f"`{form}`: " + ", ".join(parts))
        else:
            trend.append(f"`{form}`: no case with both fronts fitted")
    fitted = lock[np.isfinite(lock["froude_heavy"]) | np.isfinite(lock["froude_light"])]
    lock_text = (f"{len(fitted)} of the {len(lock)} lock-exchange cases have at least one front "
                 f"fitted over the constant-speed phase. Speed ratios: " + "; ".join(trend)
                 + ".")
    if len(lock) and not len(fitted):
        froude_note = ("No front was fitted over a constant-speed phase (between H and L - H "
                       "from the lock in at least 4 frames), so the Froude figure has no "
                       "point; it says so.")
    elif len(lock):
        froude_note = (f"The Froude figure shows the {plural(len(fitted), 'case')} with a "
                       "fitted front.")
    else:
        froude_note = "There are no lock-exchange cases, so the Froude figure is empty."
    seps = lock[np.isfinite(lock["com_sep_change"])]
    if len(seps):
        lock_text += (" The heavy-minus-light centre-of-mass separation starts at 0 (side by "
                      "side; negative: the heavy fluid lies lower than the light): by the "
                      "last frame it has changed by " + ", ".join(
                          f"{_fmt(r['com_sep_change'])} m ({_case_text(r)})"
                          for _, r in seps.iterrows()) + ".")
    if (t["status"] != "ok").any():
        lock_text += " " + T_STOP_NOTE
    # Rayleigh-Taylor and its control
    rt = t[t["layout"] == "top_bottom"].sort_values(["arrangement", "rho_ratio"])
    rt_rows = []
    for form in forms:
        for _, r in rt[rt["density"] == form].iterrows():
            rt_rows.append({"formulation": form, "arrangement": r["arrangement"],
                            "ratio": _ratio_text(r["rho_ratio"]),
                            "Atwood": r["atwood"], "status": r["status"],
                            T_STOP: r["t_end"], "W(0) (m)": r["mixing_zone_start"],
                            "max W - W(0) (m)": r["mixing_zone_max"],
                            "t(W = H/2) (s)": r["t_zone_half"],
                            "alpha": r["rt_alpha"] if np.isfinite(r["rt_alpha"])
                            else "not resolved",
                            "com separation change (m)": r["com_sep_change"]})
    index_rows = [{"formulation": r["density"], "layout": r["layout"],
                   "arrangement": r["arrangement"], "ratio": _ratio_text(r["rho_ratio"]),
                   "status": r["status"], "mixing_start": r["mixing_start"],
                   "mixing_end": r["mixing_end"],
                   "change": r["mixing_end"] - r["mixing_start"],
                   "first above 0 at t (s)": r["mixing_first_rise"]}
                  for _, r in t.sort_values(["density", "layout", "arrangement",
                                             "rho_ratio"]).iterrows()]
    fill = float(t["fill_depth"].dropna().iloc[0]) if t["fill_depth"].notna().any() else np.nan
    return {"mixing_sentences": " ".join(sentences), "mixing_diverged": diverged_table,
            "mixing_mechanism": mech_text, "mixing_lock_text": lock_text,
            "mixing_froude_note": froude_note,
            "table_lock": _md_table(pd.DataFrame(rows)) if rows else "No lock-exchange cases.",
            "table_rt": _md_table(pd.DataFrame(rt_rows)) if rt_rows else
            "No Rayleigh-Taylor cases.",
            "mixing_rt_text": _rt_text(rt, spacing),
            "mixing_index_text": _mixing_index_text(t, spacing),
            "table_mixing_index": _md_table(pd.DataFrame(index_rows)),
            "mixing_cases": f"{plural(n, 'case')}: formulations {', '.join(forms)}; layouts "
                            f"{', '.join(sorted(t['layout'].unique()))}; rest-density ratios "
                            f"{_values(t['rho_ratio'])}; arrangements "
                            f"{', '.join(sorted(a for a in t['arrangement'].unique() if a))}",
            "fill_depth": _fmt(fill), "benjamin": _fmt(BENJAMIN_FROUDE),
            "interface_ratio": _fmt(interface_ratio),
            "mixing_cell": _fmt(4.0 * spacing), "band": _fmt(spacing),
            "resolved_width": _fmt(RESOLVED_SPACINGS * spacing),
            "resolved_spacings": _fmt(RESOLVED_SPACINGS), **_formulation_text(forms)}


def _section_mixing(sw: dict) -> dict:
    mx = pd.read_csv(sw["summary"])
    if "density" not in mx:
        mx["density"] = "seed"
    for col in ("point", "fail_kind", "layout", "arrangement"):
        if col not in mx:
            mx[col] = ""
        mx[col] = mx[col].astype(object).where(mx[col].notna(), "")
    for col in ("t_end", "rho_ratio", "atwood", "fill_depth", "U_heavy", "U_light",
                "froude_heavy", "froude_light", "mixing_zone_start", "mixing_zone_max",
                "t_zone_half", "rt_alpha", "n_fit_rt", "mixing_start", "mixing_end",
                "com_sep_start", "com_sep_change", "com_dy_heavy", "com_dy_light", "spacing"):
        if col not in mx:
            mx[col] = np.nan
    t = _mixing_cases(mx, sw.get("analyses") or {})
    spacing = float(mx["spacing"].dropna().iloc[0]) if mx["spacing"].notna().any() else np.nan
    return _mixing_text(t, float(options_of(sw["spec"])["interface_ratio"]), spacing)


def _section_circle(sw: dict) -> dict:
    return _circle_text(pd.read_csv(sw["summary"]))


# what a reader needs to know of a scenario to read its section (prose, not numbers)
SCENARIO_NOTES = {
    "balloon": "The showcase throws a heavy balloon into a tank of light fluid over a disc "
               "and a wedge, without and with sideways shaking.",
    "jet": "The jet seeds particles from a nozzle into a tank, into at most "
           "`particles.max_particles` slots; with `jet.buffer` > 0 (2 h in "
           "`config/scenarios/jet.yaml`) the particles in the nozzle's buffer zone, that "
           "many h long, move at the jet's velocity.",
    "tunnel": "The tunnel feeds a channel through an inflow buffer (3 h, moving at the "
              "inflow speed), removes particles more than h past the open ends, and has a "
              "cylinder of fixed particles (plus a geometric disc so that no fluid particle "
              "ends a step inside). Without gravity or a background pressure the seed's "
              "equation of state puts the fluid behind the cylinder in tension, so the "
              "tunnel's wake thins out: read the tunnel as a demonstration of the open "
              "boundaries and the varying population, not as a validated cylinder flow.",
}
# scenarios with open sides, where mass leaves the domain
OPEN_SIDES = ("tunnel",)


def _note(sw: dict) -> str:
    return SCENARIO_NOTES.get(sw.get("scenario", ""), f"Scenario `{sw.get('scenario', '')}`.")


def _section_showcase(sw: dict) -> dict:
    return {**_open_text(pd.read_csv(sw["summary"]), fluxes=False), "scenario_note": _note(sw)}


def _section_open(sw: dict) -> dict:
    fluxes = sw.get("scenario") in OPEN_SIDES  # mass fluxes out mean something there only
    return {**_open_text(pd.read_csv(sw["summary"]), fluxes=fluxes), "scenario_note": _note(sw)}


def _section_generic(sw: dict) -> dict:
    table = pd.read_csv(sw["summary"])
    metric = options_of(sw["spec"])["metric"]
    dims = list(sw["spec"]["grid"])
    cols = [*dims, "status", "fail_kind", "t_end", "energy_ratio_end", "front_speed",
            "max_compression", *([] if _one_fluid(sw) else ["mixing_end"])]
    if metric not in cols:
        cols.append(metric)
    # a measure no run has (a front speed without a dam-break front) is left out
    shown = [c for c in cols if c in table.columns and
             (c in (*dims, "status", "fail_kind", "t_end", metric) or table[c].notna().any())]
    t = table[shown].rename(columns={"t_end": T_STOP})
    n_bad = int((table["status"] != "ok").sum())
    text = f"{len(table) - n_bad} of the {plural(len(table), 'run')} ran to the end, {n_bad} became unstable."
    ok = table[(table["status"] == "ok") & table[metric].notna()]
    grid_spec = sw["spec"]["grid"]
    what = f"the {column_label(metric, unit=False)} (`{metric}`)"
    if len(ok):
        lo, hi = ok.loc[ok[metric].idxmin()], ok.loc[ok[metric].idxmax()]
        if _fmt(lo[metric]) == _fmt(hi[metric]):
            text += (f" Among the stable runs {what} is {_fmt(lo[metric])} in every one"
                     + (" (to the digits shown)." if lo[metric] != hi[metric] else "."))
        else:
            text += (f" Among the stable runs {what} ranges from {_fmt(lo[metric])} (at "
                     f"{point_label(lo['point'], grid_spec)}) to {_fmt(hi[metric])} (at "
                     f"{point_label(hi['point'], grid_spec)}).")
    elif len(table):
        text += f" No stable run has a value of {what}."
    if n_bad:
        text += " " + T_STOP_NOTE
    grid = "; ".join(f"{n} = `{g['key']}` in {_values(g['values'])}"
                     + (f" {g['unit']}" if str(g.get("unit", "")).strip() not in DIMENSIONLESS
                        else "")
                     for n, g in grid_spec.items())
    return {"generic_sentences": text, "table_generic": _md_table(t), "metric": metric,
            "grid_text": grid}


SECTIONS = {"validation": _section_validation, "stability": _section_stability,
            "walls": _section_walls, "mixing": _section_mixing, "circle": _section_circle,
            "showcase": _section_showcase, "open": _section_open, "generic": _section_generic}
assert set(SECTIONS) == set(KINDS), "every kind of sphlab.study.KINDS has a report section"


def lattice_neighbours(ratio: float) -> tuple[int, float]:
    """(neighbours, self share) of an interior particle of a square lattice with
    h = ``ratio`` spacings and equal masses: the lattice points at distance < h, and the
    self term's share of its density by Eq. 2 (4 m/(pi h^2) against
    4 m/(pi h^2) (1 - r^2/h^2)^3 a neighbour)."""
    reach = int(math.floor(ratio))
    terms = [(1.0 - (i * i + j * j) / ratio**2) ** 3
             for i in range(-reach, reach + 1) for j in range(-reach, reach + 1)
             if (i or j) and i * i + j * j < ratio**2]
    return len(terms), 1.0 / (1.0 + sum(terms))


def _lattice_text(summary: pd.DataFrame) -> str:
    """What the runs' h gives on their initial lattice: few neighbours, a dominant self
    term (a limitation of the default h to state, from the records' h and spacing)."""
    if not {"h", "spacing"} <= set(summary.columns):
        return ""
    ratios = sorted({round(float(h) / float(sp), 6) for h, sp in
                     zip(summary["h"], summary["spacing"]) if pd.notna(h) and pd.notna(sp)})
    if not ratios:
        return ""
    parts = []
    for r in ratios:
        n, share = lattice_neighbours(r)
        parts.append(f"h = {_fmt(r)} spacings gives an interior particle {n} neighbours and "
                     f"a self term of {share:.0%} of its density (Eq. 2)")
    return ("On the square initial lattice " + "; ".join(parts) + ". With so few "
            "neighbours the density responds weakly to compression, so rho/rho0 "
            "understates it, and refining N at a fixed h/spacing does not show the "
            "convergence of the SPH sums.")


def _h_factor_text(summary: pd.DataFrame) -> str:
    if not {"h", "spacing"} <= set(summary.columns):
        return "n/a"
    factors = sorted({round(float(h) / float(s), 6) for h, s in
                      zip(summary["h"], summary["spacing"]) if pd.notna(h) and pd.notna(s)})
    return " or ".join(_fmt(f) for f in factors) or "n/a"


MASS_RULES = {
    "normalize": "masses are normalised so the mean initial density of each fluid equals "
                 "its rho0 (`particles.mass: normalize`)",
    "seed": "masses are the seed's m = rho0 A / N (A the area a fluid fills, N its "
            "particle count; `particles.mass: seed`), so a fluid's mean initial density is "
            "not set to its rho0",
}


def _where(summary: pd.DataFrame, column: str) -> dict[str, list[str]]:
    """Each value of ``column`` (a setting the run records state) -> where it holds: the
    sweeps all of whose runs have it, and single runs (`sweep` point) of a sweep whose
    runs differ. An absent column or value is ''."""
    values = (summary[column].fillna("").astype(str) if column in summary
              else pd.Series("", index=summary.index))
    sweeps = summary["sweep"] if "sweep" in summary else pd.Series("", index=summary.index)
    points = summary["point"] if "point" in summary else pd.Series("", index=summary.index)
    out: dict[str, list[str]] = {}
    for sweep in dict.fromkeys(sweeps):
        mine = (sweeps == sweep).to_numpy()
        if values[mine].nunique() == 1:
            out.setdefault(values[mine].iloc[0], []).append(f"`{sweep}`")
        else:
            for point, value in zip(points[mine], values[mine], strict=True):
                out.setdefault(value, []).append(f"`{sweep}` {point}")
    return out


def _in(places: list[str], n_settings: int) -> str:
    return "in every run" if n_settings == 1 else "in " + ", ".join(places)


def _mass_rule_text(summary: pd.DataFrame) -> str:
    """The mass rule of the runs, as their records state it (``mass_rule``)."""
    where = _where(summary, "mass_rule")
    parts = []
    for rule, places in where.items():
        said = (MASS_RULES.get(rule, f"the mass rule is `{rule}`") if rule
                else "the mass rule is not recorded")
        parts.append(f"{_in(places, len(where))} {said}")
    text = "; ".join(parts)
    return text[:1].upper() + text[1:] + "."


def _closed_unforced(check: str) -> bool:
    """A run whose energy is checked or was unchecked by choice (``energy_check`` 'on
    (...)' or 'off'), not one where forcing, sources or open sides switched the check off
    (sphlab.plan writes 'off (<reason>)' then): its energy has no work done on it."""
    return check == "off" or check.startswith("on")


def _energy_text(summary: pd.DataFrame) -> str:
    """The energy criterion as the runs applied it (``energy_check`` of their records) and
    E(t_end)/E(0) of the stable runs in a closed box without forcing."""
    where = _where(summary, "energy_check")
    checked = any(check.startswith("on") for check in where)
    listing = "; ".join(f"{check or 'not recorded'} {_in(places, len(where))}"
                        for check, places in where.items())
    if checked:
        text = ("Where the energy check is on, a run is also unstable when its total energy "
                "(kinetic + potential + internal, checked every `stability.energy_every` "
                "steps) exceeds `stability.max_energy_growth` x its initial value. The run "
                f"records' `energy_check`: {listing}.")
    else:
        text = f"No run checks the total energy (the run records' `energy_check`: {listing})."
    text += " The method is not energy-conserving: the total energy can grow as well as decay"
    text += (", and the energy check flags only growth beyond `stability.max_energy_growth` x "
             "E(0)." if checked else ".")
    if {"status", "energy_ratio_end", "energy_check"} <= set(summary.columns):
        closed = summary[(summary["status"] == "ok")
                         & summary["energy_check"].fillna("").astype(str).map(_closed_unforced)]
        ratio = closed["energy_ratio_end"].dropna()
        if len(ratio):
            text += (f" The {plural(len(ratio), 'stable run')} in a closed box without forcing "
                     f"end with E(t_end)/E(0) from {_fmt(ratio.min())} to {_fmt(ratio.max())}.")
    return text


def _one_or_set(series, digits=3) -> str:
    vals = sorted(set(v for v in series if pd.notna(v)))
    if not vals:
        return "n/a"
    if len(vals) == 1:
        return _fmt(vals[0], digits)
    return "{" + ", ".join(_fmt(v, digits) for v in vals) + "}"


def run_params(table: pd.DataFrame) -> str:
    """'N = ..., kappa = ..., mu = ..., beta = ..., t_end = ... s' of the runs of a table
    (a set where they differ), from the runs' records (the configured t_end), their
    obstacles when some have any, and the density formulation when every run used the
    same one other than the seed's."""
    parts = []
    n = table["n_initial"] if "n_initial" in table and table["n_initial"].notna().all() \
        else table.get("N")
    if n is not None:
        text = f"N = {_one_or_set(n)}"
        if "n_capacity" in table and (table["n_capacity"] != n).any():
            text += f" (initial; {_one_or_set(table['n_capacity'])} slots)"
        parts.append(text)
    for col in ("kappa", "mu", "beta"):
        if col in table:
            parts.append(f"{col} = {_one_or_set(table[col])}")
    t_end = table["t_end_config"] if "t_end_config" in table else table.get("t_end")
    if t_end is not None:
        parts.append(f"t_end = {_one_or_set(t_end)} s")
    if "obstacle_shapes" in table:
        shapes = ["" if pd.isna(v) else str(v) for v in table["obstacle_shapes"]]
        if any(shapes):
            kinds = sorted(set(shapes))
            text = (kinds[0] if len(kinds) == 1
                    else "{" + " | ".join(k or "none" for k in kinds) + "}")
            parts.append(f"obstacles: {text}")
    forms = set(table["density"].dropna().astype(str)) if "density" in table else set()
    if len(forms) == 1 and forms != {"seed"}:  # (a sweep of both has it in its grid)
        parts.append(f"density `{forms.pop()}`")
    return ", ".join(parts)


def _with_params(section: str, params: str) -> str:
    """Every figure caption of a section with the runs' parameters appended."""
    if not params:
        return section
    return re.sub(r"!\[([^\]]*)\]\(", lambda m: f"![{m.group(1)} ({params})](", section)


# The research questions of the default study (and of its quick variant, the same
# sweeps on tiny runs): a section cites its letter only in a report of those studies,
# for the sweep of that name and kind; a user's own study has no such questions.
QUESTIONS = {"kappa_mu": ("stability", "a"), "mixing": ("mixing", "b"),
             "circle": ("circle", "c")}
QUESTION_STUDIES = ("config/studies/default.yaml", "config/quick.yaml")


def question_of(sweep: str, kind: str, study_files) -> str:
    """'(b) ' for the default study's sweep answering question (b); '' otherwise."""
    ours = any(Path(f).as_posix().endswith(q) for f in study_files or ()
               for q in QUESTION_STUDIES)
    entry = QUESTIONS.get(sweep)
    return f"({entry[1]}) " if ours and entry and entry[0] == kind else ""


# --------------------------------------------------------------- Methods: what the study uses

BOX_WALLS = ("dam_break", "balloon", "jet")  # closed boxes: Eq. 7-8 on every side
OPEN_SCENARIOS = ("jet", "tunnel")


def _uses(sw: dict) -> set[str]:
    """What a sweep's runs use that the Methods describe: 'walls' (box walls), 'circle',
    'obstacles', 'source', 'open', 'front' (a dam-break front is analysed), 'validation'
    (the column's height and scaled forms), 'mixing' (the mixing index)."""
    scenario = sw.get("scenario") or ""
    kind = sw["spec"].get("kind", "generic")
    out = set()
    if scenario in BOX_WALLS or scenario == "tunnel" or not scenario:
        out.add("walls")
    if scenario == "circle":
        out.add("circle")
    if scenario in OPEN_SCENARIOS:
        out.add("source")
    if scenario == "tunnel":
        out |= {"open", "obstacles"}
    if kind == "showcase" or _has_obstacles(sw["spec"]):
        out.add("obstacles")
    if scenario == "dam_break" and kind != "mixing" and _has_front(sw):
        out.add("front")
    if kind == "validation":
        out.add("validation")
    if kind == "mixing" or (kind == "generic" and (
            not _one_fluid(sw) or str(options_of(sw["spec"])["metric"]).startswith("mixing"))):
        out.add("mixing")  # the generic table gives mixing_end (of two fluids, or its metric)
    return out


def _has_front(sw: dict) -> bool:
    """Whether a dam-break sweep's runs have a front to define: not where every column
    fills the box's width (a tank at rest, the two-fluid layers; the summary's
    ``has_front``, from :func:`sphlab.analysis.has_dam_break_front`), whatever their
    front speed (NaN also for a short run); a table without the column is taken to have
    one."""
    table = _summary_of(sw)
    if table is None or "has_front" not in table.columns:
        return True
    return bool(table["has_front"].astype(bool).any())


def _summary_of(sw: dict) -> pd.DataFrame | None:
    """A sweep's summary table (one row a run), or None where it has none to read."""
    try:
        return pd.read_csv(sw["summary"])
    except (KeyError, OSError):
        return None


def _one_fluid(sw: dict) -> bool:
    """Whether every run of a sweep has particles of one fluid only (its mixing index is
    0 by definition, not a measure)."""
    table = _summary_of(sw)
    return table is not None and "n_fluids" in table.columns and bool(
        (table["n_fluids"] < 2).all())


def _has_obstacles(spec: dict) -> bool:
    """Whether a sweep's scenario config or its ``set`` gives obstacles."""
    if any(str(k).split(".")[0] == "obstacles" for k in spec.get("set") or {}):
        return True
    try:
        import yaml

        cfg = yaml.safe_load(Path(spec.get("config", "")).read_text()) or {}
    except (OSError, ValueError):
        return False
    return bool(isinstance(cfg, dict) and cfg.get("obstacles"))


def _where_used(sweeps: list[dict], what: str) -> str:
    names = [f"`{sw['name']}`" for sw in sweeps if what in _uses(sw)]
    return ", ".join(names)


BOUNDARY_ITEMS = (
    ("walls", "**Walls (Eq. 7-8).** A component that crossed a wall at b: `x_d = 2b - x_d`,\n"
              "   `v_d = -beta v_d`."),
    ("circle", "**Circular wall.** A particle with ||x|| > R_max after the position update "
               "is mirrored\n   to the radial distance 2 R_max - r and the normal part of its "
               "velocity reversed and\n   damped by beta, `v = v - (1 + beta) (v . n) n` "
               "(the circle section gives the details)."),
    ("obstacles", "**Obstacles.** A particle that ends a step inside a disc or polygon is "
                  "reflected across\n   its nearest surface by the wall rule (the normal "
                  "velocity times -beta)."),
    ("source", "**Sources.** New particles are seeded in rows at the lattice spacing (a "
               "nozzle's rate, or\n   the tunnel's inflow), into at most "
               "`particles.max_particles` slots."),
    ("open", "**Open sides.** A particle more than h beyond the upstream or downstream side "
             "and moving\n   away is removed; an inlet buffer 3 h wide moves at the inflow "
             "speed."),
)


def _formulations(sw: dict) -> set[str]:
    """The density formulations (``physics.density``) a sweep's runs used (its summary's
    ``density`` column; the seed's when the summary has none)."""
    table = _summary_of(sw)
    if table is None or "density" not in table.columns:
        return {"seed"}
    return {str(f) for f in table["density"].dropna()} or {"seed"}


def density_methods(sweeps: list[dict]) -> str:
    """What item 3 of the Methods adds for runs that used another density formulation
    than the seed's Eq. 2 (naming the sweeps when not all did); '' when none did."""
    where = [sw for sw in sweeps if "number_density" in _formulations(sw)]
    if not where:
        return ""
    every = all(_formulations(sw) == {"number_density"} for sw in sweeps)
    who = ("Every run of the study uses" if every else
           "The runs with `physics.density: number_density` ("
           + plural(len(where), "sweep").split(" ", 1)[1] + " "
           + ", ".join(f"`{sw['name']}`" for sw in where) + ") use")
    return (f"\n   {who} the number-density form instead (Hu & Adams 2006): "
            "`rho_k = m_k [4/(pi h^2) + 4/(pi h^8) sum_j (h^2 - r_kj^2)^3]`, in which "
            "only the neighbours' positions enter, not their masses.")


def boundary_methods(sweeps: list[dict]) -> str:
    """Items 6, 7, ... of the Methods: the boundaries the study's sweeps use, each with the
    sweeps that use it when not all do."""
    items = []
    for what, text in BOUNDARY_ITEMS:
        where = [sw for sw in sweeps if what in _uses(sw)]
        if not where:
            continue
        if len(where) < len(sweeps):
            text += f" Sweeps {_where_used(sweeps, what)}."
        items.append(f"{6 + len(items)}. {text}")
    return "\n".join(items)


DEFINITIONS = {
    "front": ("the **front** x_f is the right edge of the first contiguous run,\nfrom the "
              "back wall, of floor-level cells (width 2 x spacing, height 8 x spacing) "
              "holding at\nleast 2 particles, so spray ahead of the front does not count"),
    "validation": ("the\n**residual height** h is the same construction upward at the back "
                   "wall; Z = x_f/a and\n`T = t sqrt(2g/a)`, H = h/(2a) and "
                   "`tau = t sqrt(g/a)` (a = column width)"),
    "mixing": ("the **mixing\nindex** is the particle-weighted mean over square cells of "
               "side 4 x spacing of the entropy\n`-sum_f p_f ln p_f / ln 2` of the fluid "
               "fractions (0: every cell holds one fluid, 1: every\ncell holds both in "
               "equal parts), with the cells aligned with the interface of two layers\n(at "
               "the lock, or, for one layer over the other, at the interface level in every "
               "frame) so that\nseparated layers read 0; the summary tables give it at "
               "t = 0 (`mixing_start`) and at the\nlast frame (`mixing_end`)"),
}


def definitions_text(sweeps: list[dict]) -> str:
    """'Definitions used below: ...' of what the study's sections use; '' when none."""
    used = set().union(*(_uses(sw) for sw in sweeps)) if sweeps else set()
    parts = []
    if "front" in used:
        front = DEFINITIONS["front"]
        if "validation" in used:
            front += (" (the validation section\ngives how its comparison with experiment "
                      "changes under other definitions)")
        parts.append(front)
        if "validation" in used:
            parts.append(DEFINITIONS["validation"])
    if "mixing" in used:
        parts.append(DEFINITIONS["mixing"])
    return ("Definitions used below: " + "; ".join(parts) + ".") if parts else ""


def study_text(files) -> str:
    """The study files the report comes from, each with the first sentence of its leading
    comment (what the file says it is)."""
    parts = []
    for f in files or []:
        said = ""
        try:
            lines = Path(f).read_text().splitlines()
        except OSError:
            lines = []
        comment = []
        for line in lines:
            if not line.startswith("#"):
                break
            comment.append(line.lstrip("#").strip())
        head = " ".join(comment)
        if head:
            said = head.split(". ")[0].rstrip(".")
        parts.append(f"`{f}`" + (f" ({said})" if said else ""))
    if not parts:
        return "Study files: not recorded"
    return "Study files, in the order they apply: " + "; ".join(parts)


def build_report(template: str | Path, out: str | Path, *, summary_csv, sweeps: list[dict],
                 settings: dict, sections_dir: str | Path | None = None) -> Path:
    """Fill ``template`` and write ``out`` (Markdown) atomically.

    ``sweeps``: one dict per sweep with ``name``, ``spec`` (its config entry), ``summary``
    (its summary.csv), and as its kind needs ``analyses`` ({point: Dataset}) and
    ``validation`` (validation.csv); optional ``scenario`` and ``open_sides``. Sections
    come from ``sections_dir`` (default: ``sections/`` next to the template). Figures are
    cited relative to ``out`` through ``settings["figdir"]``.
    """
    template = Path(template)
    sections_dir = Path(sections_dir) if sections_dir else template.parent / "sections"
    summary = pd.read_csv(summary_csv)
    figdir = settings.get("figdir", "../figures")
    n_bad = int((summary["status"] != "ok").sum())
    ctx = {
        "n_runs": plural(len(summary), "run"),
        "n_unstable": (f"{n_bad} of them unstable" if n_bad else "none of them unstable"),
        "provenance": provenance_line(settings.get("provenance"),
                                      settings.get("rerun_command")),
        "h_factor": _h_factor_text(summary),
        "lattice_text": _lattice_text(summary),
        "mass_rule": _mass_rule_text(summary),
        "energy_check": _energy_text(summary),
        "analysis_dir": str(Path(summary_csv).parent),
        "gate_shift": _fmt(settings.get("gate_shift_T", float("nan"))),
        "study_files": study_text(settings.get("study_files")),
        "typed_in": typed_in_text(settings.get("gate_shift_T")),
        "figdir": figdir,
        "boundary_methods": boundary_methods(sweeps),
        "density_methods": density_methods(sweeps),
        "definitions": definitions_text(sweeps),
    }
    by_name = {sw["name"]: sw for sw in sweeps}
    sections = []
    for name in ordered_sweeps({n: sw["spec"] for n, sw in by_name.items()}):
        sw = by_name[name]
        kind = sw["spec"].get("kind", "generic")
        table = pd.read_csv(sw["summary"])
        params = run_params(table)
        local = {**ctx, "sweep": name, "scenario": sw.get("scenario", ""),
                 "question": question_of(name, kind, settings.get("study_files")),
                 "n_points": plural(len(table), "run"),
                 "run_params": f"Runs of this section (from their records): {params}.",
                 **SECTIONS[kind](sw)}
        text = string.Template((sections_dir / f"{kind}.md").read_text()).substitute(local)
        text = _with_params(text, params)
        snap = sw["spec"].get("snapshots")
        if snap:
            one = table[table["point"] == snap["point"]] if "point" in table else table
            text += (f"\n![{name}: {point_label(snap['point'], sw['spec']['grid'])} "
                     f"({run_params(one if len(one) else table)})]"
                     f"({figdir}/{name}/{SNAPSHOTS.name}.png)\n")
        text += movie_links(name, sw["spec"], settings.get("moviedir", "../movies"))
        sections.append(text.strip("\n"))
    ctx["sections"] = "\n\n".join(sections)
    text = string.Template(template.read_text()).substitute(ctx)
    return write_atomically(out, lambda tmp: tmp.write_text(text), suffix=".md.tmp")


def plural(n: int, word: str) -> str:
    """'1 run', '2 runs'."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def provenance_line(prov: dict | None, command: str | None = None) -> str:
    """Date, code (sphlab version, commit, sources digest), libraries and CPU of the report,
    from sphlab.provenance, and ``command``, the one that makes the same study again."""
    if not prov:
        return ""
    get = lambda k: prov.get(k, "n/a")  # noqa: E731
    commit = str(get("git_commit"))
    libs = ", ".join(f"{name} {get(key)}" for name, key in (
        ("Python", "python_version"), ("numpy", "numpy_version"), ("numba", "numba_version"),
        ("xarray", "xarray_version"), ("netCDF4", "netCDF4_version"),
        ("Snakemake", "snakemake_version")) if key in prov)
    text = (f"Made {get('date_created')} by sphlab {get('sphlab_version')} (commit {commit}, "
            f"sources sha256 {str(get('sphlab_source_sha256'))[:16]}; {libs}; "
            f"{get('cpu_model')}{target_text(prov)}).")
    if not command:
        return text
    if commit == "none":
        where = "the sphlab sources of that digest (no git commit was recorded)"
    elif commit.endswith("-dirty"):
        where = "the sphlab sources of that digest (the commit had local changes)"
    else:
        where = f"commit {commit}"
    return text + f" To make it again: `{command}` with {where}."


def movie_links(sweep: str, spec: dict, moviedir: str) -> str:
    """A line linking the sweep's movies (MP4), labelled by point; '' when it has none.
    The paths are percent-encoded (a point may hold a space: 'fname~my water', which ends
    a Markdown link's path as written)."""
    from urllib.parse import quote

    chosen = spec.get("movie", [])
    chosen = points(spec) if chosen == "all" else list(chosen)
    if not chosen:
        return ""
    links = ", ".join(f"[{point_label(p, spec['grid'])}]"
                      f"({quote(f'{moviedir}/{sweep}/{p}.mp4', safe='/~.-_')})"
                      for p in chosen)
    return f"\n{'Movie' if len(chosen) == 1 else 'Movies'} of `{sweep}`: {links}.\n"


def cited_figures(report_md: str | Path) -> list[str]:
    """The image paths a Markdown report cites (``![...](path)``)."""
    return re.findall(r"!\[[^\]]*\]\(([^)]+)\)", Path(report_md).read_text())
