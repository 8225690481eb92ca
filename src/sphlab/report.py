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

from sphlab.analysis import predicted_kappa_limit, predicted_mu_limit
from sphlab.io import write_atomically
from sphlab.study import KINDS, SNAPSHOTS, options_of, ordered_sweeps, point_label, points


def _fmt(x, digits=3):
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "n/a"
    if isinstance(x, int | np.integer):
        return f"{int(x)}"
    return f"{float(x):.{digits}g}"


def _from_to(what: str, a, b, unit: str = "") -> str:
    """'changes <what> from a to b <unit>', or 'leaves <what> at a <unit>' when the two
    agree to the digits shown."""
    u = f" {unit}" if unit else ""
    fa, fb = _fmt(a), _fmt(b)
    if fa == fb and fa != "n/a":
        return f"leaves {what} at {fa}{u}"
    return f"changes {what} from {fa} to {fb}{u}"


def _md_table(df: pd.DataFrame, digits=3) -> str:
    cols = list(df.columns)
    lines = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for _, row in df.iterrows():
        cells = [v if isinstance(v, str) else _fmt(v, digits) for v in row.tolist()]
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def _values(series) -> str:
    vals = sorted(set(series))
    return "{" + ", ".join(_fmt(v) for v in vals) + "}"


def _stability_text(km: pd.DataFrame) -> dict:
    h, dt = float(km["h"].iloc[0]), float(km["dt"].iloc[0])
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
            f"{len(gain)} of the {plural(len(ok_runs), 'run')} that finished end with more total energy "
            f"than they started with (E(t_end)/E(0) up to {_fmt(gain['energy_ratio_end'].max())},"
            f" at kappa in {_values(gain['kappa'])}, mu in {_values(gain['mu'])}): energy is "
            f"gained below the instability threshold too.")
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
            + _from_to("the maximum compression max |rho/rho0 - 1|", lo["max_compression"],
                       hi["max_compression"])
            + " and " + _from_to("the front speed", lo["front_speed"], hi["front_speed"], "m/s")
            + ".")
    ok_mu = by_mu[by_mu["status"] == "ok"]
    if len(ok_mu) >= 2:
        lo, hi = ok_mu.iloc[0], ok_mu.iloc[-1]
        sentences.append(
            f"At kappa = {_fmt(k0)}, raising mu from {_fmt(lo['mu'])} to {_fmt(hi['mu'])} "
            + _from_to("the energy left at the end, E(t_end)/E(0),", lo["energy_ratio_end"],
                       hi["energy_ratio_end"])
            + " and " + _from_to("the front speed", lo["front_speed"], hi["front_speed"], "m/s")
            + ".")
    rename = {"front_speed": "front speed (m/s)", "max_compression": "max compression",
              "energy_ratio_end": "E(t_end)/E(0)"}
    return {"behaviour_sentences": " ".join(sentences),
            "table_by_kappa": _md_table(by_k.rename(columns=rename)),
            "table_by_mu": _md_table(by_mu.rename(columns=rename)),
            "slice_mu": _fmt(mu0), "slice_kappa": _fmt(k0)}


def _beta_text(bt: pd.DataFrame) -> dict:
    t = bt.sort_values("beta")[["beta", "status", "energy_ratio_end"]].copy()
    t["energy lost"] = 1 - t["energy_ratio_end"]
    ok = t[t["status"] == "ok"]
    text = ""
    if len(ok) >= 2:
        text = (f"By the end of the run the dam break has lost {_fmt(ok['energy lost'].iloc[0])}"
                f" of its total energy at beta = {_fmt(ok['beta'].iloc[0])} and "
                f"{_fmt(ok['energy lost'].iloc[-1])} at beta = {_fmt(ok['beta'].iloc[-1])}.")
    return {"beta_sentences": text,
            "table_beta": _md_table(t.rename(columns={"energy_ratio_end": "E(t_end)/E(0)"}))}


def _validation_text(val: pd.DataFrame) -> dict:
    cols = ["N", "status", "rms_Z_raw", "rms_Z_shifted", "rms_H_raw", "rms_H_shifted",
            "n_Z_raw", "n_H_raw"]
    full = val.sort_values("N")
    t = full[cols]
    finest = full.iloc[-1]
    met_z = finest["rms_Z_shifted"] <= 0.10 or finest["rms_Z_raw"] <= 0.10
    met_h = finest["rms_H_shifted"] <= 0.05 or finest["rms_H_raw"] <= 0.05
    text = (
        f"At the finest resolution (N = {int(finest['N'])}) the RMS of Z_sim - Z_exp over "
        f"the {int(finest['n_Z_raw'])} points of Table 2 is {_fmt(finest['rms_Z_raw'])} raw "
        f"and {_fmt(finest['rms_Z_shifted'])} with the gate shift; the RMS of H_sim - H_exp "
        f"over the {int(finest['n_H_raw'])} points of Table 6 is {_fmt(finest['rms_H_raw'])} "
        f"raw and {_fmt(finest['rms_H_shifted'])} shifted. The goal (RMS Z <= 0.10, "
        f"RMS H <= 0.05) is {'met' if met_z else 'not met'} for the front and "
        f"{'met' if met_h else 'not met'} for the height.")
    if "mean_Z_raw" in finest and pd.notna(finest["mean_Z_raw"]):
        ahead = finest["mean_Z_raw"] > 0
        text += (f" On average the simulated front is {'ahead of' if ahead else 'behind'} the "
                 f"experiment by {_fmt(abs(finest['mean_Z_raw']))} in Z (raw).")
    return {"validation_sentences": text, "table_validation": _md_table(t),
            "n_resolutions": str(len(t)),
            "column_a": _fmt(float(finest["a"])) if "a" in finest else "n/a",
            "validation_params": (f"kappa = {_fmt(finest['kappa'])} (sound speed "
                                  f"{_fmt(math.sqrt(finest['kappa']))} m/s), mu = "
                                  f"{_fmt(finest['mu'])}, beta = {_fmt(finest['beta'])}")
            if "kappa" in finest else "n/a",
            "resolutions": ", ".join(str(int(n)) for n in t["N"])}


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
    return _beta_text(pd.read_csv(sw["summary"]))


BENJAMIN_FROUDE = 0.5  # Benjamin (1968): energy-conserving current filling half the depth


def _form_order(forms) -> list[str]:
    return sorted(set(forms), key=lambda d: (d != "seed", d))


def _mixing_cases(mx: pd.DataFrame, analyses: dict) -> pd.DataFrame:
    """The summary rows of a mixing sweep with, from the analyses, the failure reason and
    the density deviation of the first frame."""
    t = mx.copy()
    reasons, dev0, heavy_dy, heavy_dx = [], [], [], []
    for point in t["point"]:
        an = analyses.get(point)
        if an is None:
            reasons.append("")
            dev0.append(np.nan)
            heavy_dy.append(np.nan)
            heavy_dx.append(np.nan)
            continue
        reasons.append(str(an.attrs.get("unstable_reason", "")))
        dev0.append(float(an["max_compression"].values[0]))
        rho0 = np.atleast_1d(an.attrs.get("fluid_rho0", [1.0, 1.0]))
        heavy = 0 if rho0[0] > rho0[1] else 1
        com = an["com_y"].sel(fluid=heavy).values
        heavy_dy.append(float(com[-1] - com[0]))
        comx = an["com_x"].sel(fluid=heavy).values if "com_x" in an else [np.nan]
        heavy_dx.append(float(comx[-1] - comx[0]))
    return t.assign(reason=reasons, dev0=dev0, heavy_dy=heavy_dy, heavy_dx=heavy_dx)


def _ratio_text(r) -> str:
    return f"1:{_fmt(r)}"


def _deviation(fr) -> str:
    if not np.isfinite(fr):
        return "n/a"
    return f"{_fmt(fr)} ({100 * (fr - BENJAMIN_FROUDE) / BENJAMIN_FROUDE:+.0f} %)"


def _mixing_text(t: pd.DataFrame, interface_ratio: float) -> dict:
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
    diverged = ["| formulation | layout | ratio | t (s) | reason |", "|---|---|---|---|---|"]
    for _, r in bad.iterrows():
        diverged.append(f"| {r['density']} | {r['layout']} | {_ratio_text(r['rho_ratio'])} | "
                        f"{_fmt(r['t_end'])} | {r['reason'] or r['fail_kind']} |")
    diverged_table = "\n".join(diverged) if len(bad) else "None: every case ran to the end."
    # the mechanism at t = 0
    first = t[(t["layout"] == "top_bottom")]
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
                      "with fewer neighbours is part of both).")
    else:
        mech_text = ""
    # lock exchange
    lock = t[t["layout"] == "side_by_side"].sort_values("rho_ratio")
    rows, trend = [], []
    for form in forms:
        g = lock[lock["density"] == form]
        for _, r in g.iterrows():
            rows.append({"formulation": form, "ratio": _ratio_text(r["rho_ratio"]),
                         "status": r["status"], "t_end (s)": r["t_end"],
                         "U_heavy (m/s)": r["U_heavy"], "U_light (m/s)": r["U_light"],
                         "Fr_heavy (dev. from 1/2)": _deviation(r["froude_heavy"]),
                         "Fr_light (dev. from 1/2)": _deviation(r["froude_light"]),
                         "U_light/U_heavy": r["U_light"] / r["U_heavy"]
                         if r["U_heavy"] else np.nan})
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
    # Rayleigh-Taylor
    rt = t[t["layout"] == "top_bottom"].sort_values("rho_ratio")
    rt_rows = []
    for form in forms:
        for _, r in rt[rt["density"] == form].iterrows():
            rt_rows.append({"formulation": form, "ratio": _ratio_text(r["rho_ratio"]),
                            "Atwood": r["atwood"], "status": r["status"],
                            "t_end (s)": r["t_end"], "max W (m)": r["mixing_zone_max"],
                            "t(W = H/2) (s)": r["t_zone_half"], "alpha": r["rt_alpha"],
                            "mixing index at t_end": r["mixing_end"],
                            "heavy centre of mass dy (m)": r["heavy_dy"]})
    fill = float(t["fill_depth"].dropna().iloc[0]) if t["fill_depth"].notna().any() else np.nan
    return {"mixing_sentences": " ".join(sentences), "mixing_diverged": diverged_table,
            "mixing_mechanism": mech_text, "mixing_lock_text": lock_text,
            "table_lock": _md_table(pd.DataFrame(rows)) if rows else "No lock-exchange cases.",
            "table_rt": _md_table(pd.DataFrame(rt_rows)) if rt_rows else
            "No Rayleigh-Taylor cases.",
            "mixing_cases": f"{plural(n, 'case')}: formulations {', '.join(forms)}; layouts "
                            f"{', '.join(sorted(t['layout'].unique()))}; rest-density ratios "
                            f"{_values(t['rho_ratio'])}",
            "fill_depth": _fmt(fill), "benjamin": _fmt(BENJAMIN_FROUDE),
            "interface_ratio": _fmt(interface_ratio)}


def _section_mixing(sw: dict) -> dict:
    mx = pd.read_csv(sw["summary"])
    if "density" not in mx:
        mx["density"] = "seed"
    for col in ("point", "fail_kind", "layout"):
        if col not in mx:
            mx[col] = ""
    for col in ("t_end", "rho_ratio", "atwood", "fill_depth", "U_heavy", "U_light",
                "froude_heavy", "froude_light", "mixing_zone_max", "t_zone_half", "rt_alpha",
                "mixing_end"):
        if col not in mx:
            mx[col] = np.nan
    t = _mixing_cases(mx, sw.get("analyses") or {})
    return _mixing_text(t, float(options_of(sw["spec"])["interface_ratio"]))


def _section_circle(sw: dict) -> dict:
    return _circle_text(pd.read_csv(sw["summary"]))


# what a reader needs to know of a scenario to read its section (prose, not numbers)
SCENARIO_NOTES = {
    "balloon": "The showcase throws a heavy balloon into a tank of light fluid over a disc "
               "and a wedge, without and with sideways shaking.",
    "jet": "The jet seeds particles from a nozzle into a tank up to a cap on N.",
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
            "max_compression", "mixing_end"]
    if metric not in cols:
        cols.append(metric)
    t = table[[c for c in cols if c in table.columns]]
    n_bad = int((table["status"] != "ok").sum())
    text = f"{len(table) - n_bad} of the {plural(len(table), 'run')} ran to the end, {n_bad} became unstable."
    ok = table[(table["status"] == "ok") & table[metric].notna()]
    if len(ok):
        lo, hi = ok.loc[ok[metric].idxmin()], ok.loc[ok[metric].idxmax()]
        text += (f" Among the stable runs `{metric}` ranges from {_fmt(lo[metric])} (at "
                 f"{point_label(lo['point'], sw['spec']['grid'])}) to {_fmt(hi[metric])} (at "
                 f"{point_label(hi['point'], sw['spec']['grid'])}).")
    grid = "; ".join(f"{n} = `{g['key']}` in {_values(g['values'])}"
                     for n, g in sw["spec"]["grid"].items())
    return {"generic_sentences": text, "table_generic": _md_table(t), "metric": metric,
            "grid_text": grid}


SECTIONS = {"validation": _section_validation, "stability": _section_stability,
            "walls": _section_walls, "mixing": _section_mixing, "circle": _section_circle,
            "showcase": _section_showcase, "open": _section_open, "generic": _section_generic}
assert set(SECTIONS) == set(KINDS), "every kind of sphlab.study.KINDS has a report section"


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
        "provenance": provenance_line(settings.get("provenance")),
        "h_factor": _h_factor_text(summary),
        "mass_rule": _mass_rule_text(summary),
        "energy_check": _energy_text(summary),
        "analysis_dir": str(Path(summary_csv).parent),
        "gate_shift": _fmt(settings.get("gate_shift_T", float("nan"))),
        "figdir": figdir,
    }
    by_name = {sw["name"]: sw for sw in sweeps}
    sections = []
    for name in ordered_sweeps({n: sw["spec"] for n, sw in by_name.items()}):
        sw = by_name[name]
        kind = sw["spec"].get("kind", "generic")
        local = {**ctx, "sweep": name, "scenario": sw.get("scenario", ""),
                 "n_points": plural(len(pd.read_csv(sw["summary"])), "run"),
                 **SECTIONS[kind](sw)}
        text = string.Template((sections_dir / f"{kind}.md").read_text()).substitute(local)
        snap = sw["spec"].get("snapshots")
        if snap:
            text += (f"\n![{name}: {point_label(snap['point'], sw['spec']['grid'])}]"
                     f"({figdir}/{name}/{SNAPSHOTS.name}.png)\n")
        text += movie_links(name, sw["spec"], settings.get("moviedir", "../movies"))
        sections.append(text.strip("\n"))
    ctx["sections"] = "\n\n".join(sections)
    text = string.Template(template.read_text()).substitute(ctx)
    return write_atomically(out, lambda tmp: tmp.write_text(text), suffix=".md.tmp")


def plural(n: int, word: str) -> str:
    """'1 run', '2 runs'."""
    return f"{n} {word}" if n == 1 else f"{n} {word}s"


def provenance_line(prov: dict | None) -> str:
    """Date, sphlab version and commit of the report, from sphlab.provenance."""
    if not prov:
        return ""
    return (f"Made {prov.get('date_created', 'n/a')} by sphlab "
            f"{prov.get('sphlab_version', 'n/a')} (commit {prov.get('git_commit', 'n/a')}"
            f"; numpy {prov.get('numpy_version', 'n/a')}, numba "
            f"{prov.get('numba_version', 'n/a')}; {prov.get('cpu_model', 'n/a')}).")


def movie_links(sweep: str, spec: dict, moviedir: str) -> str:
    """A line linking the sweep's movies (MP4), labelled by point; '' when it has none."""
    chosen = spec.get("movie", [])
    chosen = points(spec) if chosen == "all" else list(chosen)
    if not chosen:
        return ""
    links = ", ".join(f"[{point_label(p, spec['grid'])}]({moviedir}/{sweep}/{p}.mp4)"
                      for p in chosen)
    return f"\n{'Movie' if len(chosen) == 1 else 'Movies'} of `{sweep}`: {links}.\n"


def cited_figures(report_md: str | Path) -> list[str]:
    """The image paths a Markdown report cites (``![...](path)``)."""
    return re.findall(r"!\[[^\]]*\]\(([^)]+)\)", Path(report_md).read_text())
