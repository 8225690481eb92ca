"""The report of a user's own study says what that study ran: its scenario, its
formulations, its boundaries, its grid's labels and units; no sentence or heading of the
default study leaks in. Built with the real templates from hand-made sweep tables."""

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from sphlab import report as R

ROOT = Path(__file__).resolve().parents[1]


def _report(tmp_path, sweeps, study_files=None):
    """build_report with the real template and sections; ``sweeps``: (name, spec,
    scenario, table) each."""
    folder = tmp_path / "analysis"
    folder.mkdir(exist_ok=True)
    entries, tables = [], []
    for name, spec, scenario, table in sweeps:
        table = table.assign(sweep=name)
        if "point" not in table:
            dims = list(spec["grid"])
            table["point"] = ["/".join(f"{d}~{r[d]}" for d in dims)
                              for _, r in table.iterrows()]
        path = folder / f"{name}.csv"
        table.to_csv(path, index=False)
        tables.append(table)
        entries.append({"name": name, "spec": spec, "scenario": scenario, "summary": path,
                        "analyses": {}})
    pd.concat(tables).to_csv(folder / "summary.csv", index=False)
    out = R.build_report(ROOT / "report" / "template.md", tmp_path / "report.md",
                         summary_csv=folder / "summary.csv", sweeps=entries,
                         settings={"study_files": study_files or ["my.yaml"]})
    return " ".join(out.read_text().split())


def _walls(beta=(0.0, 0.5, 1.0), ratio=(1.0852, 1.09, 1.11), unit=None):
    entry = {"key": "walls.beta", "values": list(beta), "label": "wall damping"}
    if unit is not None:
        entry["unit"] = unit
    spec = {"kind": "walls", "grid": {"beta": entry}}
    table = pd.DataFrame({"beta": list(beta), "status": "ok", "energy_ratio_end": list(ratio),
                          "N": 568, "kappa": 100.0, "mu": 0.1, "t_end": 0.4})
    return spec, table


def _mixing(forms=("number_density",), alpha=(np.nan,), ratio=4.0):
    """A mixing sweep: for each formulation, heavy on top (alpha given) and the control."""
    rows = []
    for form in forms:
        for arr, layout, a in (("heavy on top", "top_bottom", alpha[0]),
                               ("light on top", "top_bottom", np.nan),
                               ("heavy right", "side_by_side", np.nan)):
            rows.append({"density": form, "layout": layout, "arrangement": arr,
                         "rho1": ratio if arr != "light on top" else 250.0,
                         "rho_ratio": ratio, "atwood": 0.6, "status": "ok",
                         "t_end": 0.3, "fill_depth": 0.25, "spacing": 0.029,
                         "mixing_zone_start": 0.0, "mixing_zone_max": 0.03,
                         "rt_alpha": a, "n_fit_rt": 5 if np.isfinite(a) else 0,
                         "mixing_start": 0.0, "mixing_end": 0.1,
                         "com_sep_change": -0.01, "com_sep_start": 0.13,
                         "com_dy_heavy": -0.01, "com_dy_light": 0.0})
    table = pd.DataFrame(rows)
    grid = {"layout": {"key": "dam_break.layout", "values": ["top_bottom", "side_by_side"],
                       "label": ""},
            "rho1": {"key": "fluids.1.rho0", "values": [250.0, ratio]}}
    if len(forms) > 1:
        grid = {"density": {"key": "physics.density", "values": list(forms)}, **grid}
    table["point"] = [(f"density~{r['density']}/" if len(forms) > 1 else "")
                      + f"layout~{r['layout']}/rho1~{r['rho1']}" for _, r in table.iterrows()]
    return {"kind": "mixing", "grid": grid}, table


def test_walls_on_the_circle_name_the_circle_not_the_dam_break(tmp_path):
    spec, table = _walls()
    text = _report(tmp_path, [("cbeta", spec, "circle", table)])
    assert "the dam break" not in text
    assert ("By the end of the run the sloshing in the circle (scenario `circle`) has gained "
            "0.0852") in text


def test_walls_of_the_dam_break_still_say_the_dam_break():
    spec, table = _walls()
    text = R._beta_text(table, "dam_break")["beta_sentences"]
    assert text.startswith("By the end of the run the dam break has gained 0.0852")


def test_a_mixing_sweep_under_one_formulation_says_only_that(tmp_path):
    spec, table = _mixing(("number_density",))
    text = _report(tmp_path, [("mix", spec, "dam_break", table)])
    assert "both density formulations" not in text
    assert "under each formulation" not in text and "both formulations" not in text
    assert ("Every case runs under one density formulation (`physics.density`, the same in "
            "every run): `number_density`, rho_k = m_k n_k") in text
    assert "heavy-over-light case under `number_density`." in text
    assert "is part of both" not in text and "fewer neighbours is part of it)" in text


def test_a_mixing_sweep_under_both_formulations_reads_as_before(tmp_path):
    spec, table = _mixing(("seed", "number_density"))
    text = _report(tmp_path, [("mix", spec, "dam_break", table)])
    assert ("Each case runs under both density formulations (`physics.density`): `seed`, "
            "Eq. 2, where rho_k sums the neighbours' masses, and `number_density`, rho_k = "
            "m_k n_k with n_k the kernel-weighted number density (Hu & Adams 2006), where "
            "only the neighbours' positions enter.") in text
    assert "**How the seed method handles two rest densities, and why.**" in text
    assert "heavy-over-light case under each formulation." in text


def test_question_letters_only_in_the_default_study(tmp_path):
    spec, table = _mixing(("number_density",))
    mine = _report(tmp_path, [("mixing", spec, "dam_break", table)])
    assert "## How two fluids of different rest density behave (sweep `mixing`)" in \
        mine.replace("# ", "\n# ").replace("\n", "")
    assert "(b)" not in mine
    default = _report(tmp_path / "..", [("mixing", spec, "dam_break", table)],
                      study_files=["config/config.yaml", "config/studies/default.yaml"])
    assert "## (b) How two fluids of different rest density behave" in default
    assert R.question_of("kappa_mu", "stability", ["config/quick.yaml"]) == "(a) "
    assert R.question_of("kappa_mu", "generic", ["config/studies/default.yaml"]) == ""
    assert R.question_of("circle", "circle", ["my.yaml"]) == ""


def test_rayleigh_taylor_says_the_other_cases_do_not_resolve_the_zone():
    spec, table = _mixing(("seed", "number_density"), alpha=(0.05,))
    table.loc[table["density"] == "number_density", ["rt_alpha", "n_fit_rt"]] = [np.nan, 1]
    rt = table[table["layout"] == "top_bottom"]
    text = R._rt_text(rt, 0.029)
    assert "alpha is fitted in `seed` heavy on top 1:4 (alpha = 0.05, 5 frames)" in text
    assert "the other cases do not resolve the zone (W - W(0) > 2 spacings" in text
    assert "the other cases resolve" not in text
    none = R._rt_text(rt.assign(rt_alpha=np.nan), 0.029)
    assert "no case resolves the zone (W - W(0) > 2 spacings = 0.058 m in at least 3 " \
           "frames below H/2): alpha not resolved" in none


def test_methods_describe_the_boundaries_and_definitions_the_study_uses(tmp_path):
    spec, table = _walls()
    circle = _report(tmp_path, [("cbeta", spec, "circle", table)])
    methods = circle[:circle.index("## Energy lost")]
    assert "Walls (Eq. 7-8)" not in methods and "**front**" not in methods
    assert "6. **Circular wall.** A particle with ||x|| > R_max" in methods
    assert "Definitions used below" not in methods  # nothing of a dam break or two fluids

    jet = _report(tmp_path / "..", [("jet", {"kind": "open", "grid": {"angle": {
        "key": "jet.angle", "values": [-20.0]}}}, "jet",
        pd.DataFrame({"angle": [-20.0], "status": ["ok"]}))])
    methods = jet[:jet.index("## Sources")]
    assert "6. **Walls (Eq. 7-8).**" in methods and "7. **Sources.**" in methods
    assert "**front**" not in methods and "Circular wall" not in methods


def test_methods_of_a_dam_break_study_keep_the_front_definition(tmp_path):
    spec, table = _walls()
    text = _report(tmp_path, [("beta", spec, "dam_break", table)])
    assert "6. **Walls (Eq. 7-8).** A component that crossed a wall at b: `x_d = 2b - x_d`, " \
           "`v_d = -beta v_d`." in text
    assert ("Definitions used below: the **front** x_f is the right edge of the first "
            "contiguous run, from the back wall, of floor-level cells") in text
    assert "**residual height**" not in text  # no validation sweep


def test_generic_sentences_units_and_columns(tmp_path):
    grid = {"beta": {"key": "walls.beta", "values": [0.5, 1.0], "label": "wall damping",
                     "unit": "1"},
            "kappa": {"key": "physics.kappa", "values": [100.0]}}
    table = pd.DataFrame({"beta": [0.5, 1.0, 1.0], "kappa": [100.0, 100.0, 100.0],
                          "point": ["beta~0.5/kappa~100.0", "beta~1.0/kappa~100.0",
                                    "beta~1.0/kappa~100.0"],
                          "status": ["ok", "ok", "unstable"], "t_end": [0.3, 0.3, 0.12],
                          "max_compression": [525.0, 525.0, 900.0]})
    got = R._section_generic({"spec": {"grid": grid, "options": {"metric": "max_compression"}},
                              "summary": _csv(tmp_path, table)})
    text = got["generic_sentences"]
    assert "ranges from 525 (at" not in text
    assert ("Among the stable runs the largest density deviation, max |rho/rho0 - 1| "
            "(`max_compression`) is 525 in every one.") in text
    assert "t_stop is the time of a run's last saved frame" in text
    header = got["table_generic"].splitlines()[0]
    assert "t_stop (s)" in header and "t_end" not in header
    assert " 1 " not in got["grid_text"] and "beta = `walls.beta` in {0.5, 1}" in got["grid_text"]
    # a dimensionless unit prints no unit in a point's label
    assert R.point_label("beta~1.0/kappa~100.0", grid) == "wall damping = 1.0, kappa = 100.0"
    assert R.movie_links("s", {"grid": grid, "movie": ["beta~1.0/kappa~100.0"]}, "m") == \
        "\nMovie of `s`: [wall damping = 1.0, kappa = 100.0](m/s/beta~1.0/kappa~100.0.mp4).\n"
    # a point with a space: the path stays one Markdown link path
    names = {"fname": {"key": "fluids.0.name", "values": ["my water"]}}
    assert R.movie_links("s", {"grid": names, "movie": ["fname~my water"]}, "../movies") == \
        "\nMovie of `s`: [fname = my water](../movies/s/fname~my%20water.mp4).\n"


def test_a_varying_metric_still_ranges(tmp_path):
    grid = {"v": {"key": "balloon.v", "values": [0.0, -2.0], "label": "throw speed",
                  "unit": "m/s"}}
    table = pd.DataFrame({"v": [0.0, -2.0], "point": ["v~0.0", "v~-2.0"], "status": "ok",
                          "t_end": 0.25, "max_compression": [0.29, 0.621]})
    got = R._section_generic({"spec": {"grid": grid, "options": {"metric": "max_compression"}},
                              "summary": _csv(tmp_path, table)})
    assert ("ranges from 0.29 (at throw speed = 0.0 m/s) to 0.621 (at throw speed = -2.0 "
            "m/s)") in got["generic_sentences"]
    assert "t_stop" not in got["generic_sentences"]  # no unstable run: nothing to explain
    # a balloon has no dam-break front: no column of n/a front speeds
    table["front_speed"] = np.nan
    got = R._section_generic({"spec": {"grid": grid, "options": {"metric": "max_compression"}},
                              "summary": _csv(tmp_path, table)})
    assert "front_speed" not in got["table_generic"]


def test_no_fitted_front_speed_is_said_so():
    km = pd.DataFrame({"kappa": [100.0, 1000.0], "mu": [0.1, 0.1], "status": ["ok", "ok"],
                       "front_speed": [np.nan, np.nan], "max_compression": [0.4, 0.3],
                       "energy_ratio_end": [0.9, 0.8]})
    text = R._behaviour_text(km, 0.1, 100.0)["behaviour_sentences"]
    assert "n/a" not in text
    assert "has no fitted front speed at either end" in text


def test_mixing_tables_name_the_stop_time(tmp_path):
    spec, table = _mixing(("number_density",))
    table.loc[0, ["status", "t_end"]] = ["unstable", 0.12]
    text = _report(tmp_path, [("mix", spec, "dam_break", table)])
    assert "| t_stop (s) |" in text and "| t_end (s) |" not in text
    assert "t_stop is the time of a run's last saved frame" in text


def _csv(tmp_path, table):
    path = tmp_path / "t.csv"
    table.to_csv(path, index=False)
    return path


def test_grid_values_that_are_not_numbers_are_written_as_given():
    """A gravity grid of "[0, -5]" strings: the report failed converting them to float."""
    from sphlab.report import _fmt, _values

    assert _fmt("[0, -5]") == "[0, -5]"
    assert _values(["[0, -9.81]", "[0, -5]", "[0, -5]"]) == "{[0, -5], [0, -9.81]}"
    assert _values([1000.0, 100.0, 500.0, 2.5e5]) == "{100, 500, 1000, 2.5e+05}"


def test_a_dimensionless_unit_is_not_shown_in_legends_and_titles():
    from sphlab.study import param_label

    assert param_label("beta", 1.0, {"label": "wall damping", "unit": "1"}) == "wall damping = 1.0"
    assert param_label("v", -2.0, {"label": "throw speed", "unit": "m/s"}) == (
        "throw speed = -2.0 m/s")


@pytest.mark.parametrize("n_fluids", [1, 2])
def test_a_one_fluid_sweep_has_no_mixing_column_nor_method(tmp_path, n_fluids):
    """A run of one fluid has a mixing index of 0 by definition: its generic table and
    the Methods leave mixing out; a sweep of two fluids keeps both."""
    grid = {"v": {"key": "balloon.v", "values": [0.0, -2.0], "label": "throw speed",
                  "unit": "m/s"}}
    table = pd.DataFrame({"v": [0.0, -2.0], "point": ["v~0.0", "v~-2.0"], "status": "ok",
                          "t_end": 0.25, "max_compression": [0.29, 0.621],
                          "mixing_end": [0.0, 0.0] if n_fluids == 1 else [0.2, 0.4],
                          "n_fluids": n_fluids})
    sw = {"spec": {"grid": grid, "options": {"metric": "max_compression"}},
          "summary": _csv(tmp_path, table), "scenario": "balloon"}
    got = R._section_generic(sw)
    assert ("mixing_end" in got["table_generic"]) == (n_fluids == 2)
    assert ("mixing" in R._uses(sw)) == (n_fluids == 2)


def test_a_one_fluid_sweep_whose_metric_is_mixing_keeps_its_method(tmp_path):
    """A sweep that asks for the mixing index as its metric gets its column and the
    Methods that define it, one fluid or not."""
    grid = {"v": {"key": "balloon.v", "values": [0.0, -2.0], "label": "throw speed",
                  "unit": "m/s"}}
    table = pd.DataFrame({"v": [0.0, -2.0], "point": ["v~0.0", "v~-2.0"], "status": "ok",
                          "t_end": 0.25, "max_compression": [0.29, 0.621],
                          "mixing_end": [0.0, 0.0], "n_fluids": 1})
    sw = {"spec": {"grid": grid, "options": {"metric": "mixing_end"}},
          "summary": _csv(tmp_path, table), "scenario": "balloon"}
    assert "mixing_end" in R._section_generic(sw)["table_generic"]
    assert "mixing" in R._uses(sw)


def test_runs_of_the_number_density_form_are_described_in_the_methods(tmp_path):
    """A sweep run with physics.density: number_density gets its density form in the
    Methods (naming the sweep when others used the seed's Eq. 2) and in its captions."""
    base = {"point": ["a"], "status": "ok", "n_initial": 100, "kappa": 100.0, "mu": 0.1,
            "beta": 0.75, "t_end_config": 0.3}
    nd = {"name": "twofluid", "summary": _csv(_dir(tmp_path / "nd"), pd.DataFrame(
        {**base, "density": "number_density"}))}
    seed = {"name": "plain", "summary": _csv(_dir(tmp_path / "s"), pd.DataFrame(
        {**base, "density": "seed"}))}
    assert R.density_methods([seed]) == ""
    only = R.density_methods([nd])
    assert "Every run of the study uses the number-density form" in only
    assert "sum_j (h^2 - r_kj^2)^3" in only and "sum_j m_j" not in only
    assert "(sweep `twofluid`)" in R.density_methods([seed, nd])
    assert R.run_params(pd.read_csv(nd["summary"])).endswith("density `number_density`")
    assert "density" not in R.run_params(pd.read_csv(seed["summary"]))


def _dir(path):
    path.mkdir()
    return path


def test_the_report_says_what_made_it_and_how_to_make_it_again():
    prov = {"date_created": "2026-12-24T06:00:00Z", "sphlab_version": "0.1.0",
            "git_commit": "abc123", "sphlab_source_sha256": "f" * 64,
            "python_version": "3.11.7", "numpy_version": "2.4", "numba_version": "0.68",
            "xarray_version": "2026.9", "netCDF4_version": "1.7", "snakemake_version": "9.27",
            "cpu_model": "AMD EPYC"}
    line = R.provenance_line(prov, "snakemake -j2 --configfile config/quick.yaml")
    assert "commit abc123, sources sha256 ffffffffffffffff; Python 3.11.7" in line
    assert "Snakemake 9.27; AMD EPYC)" in line
    assert "Snakemake 9.27; AMD EPYC (LLVM znver5))" in R.provenance_line(
        {**prov, "cpu_target": "znver5"})  # which of two CPUs named AMD EPYC
    assert line.endswith("To make it again: `snakemake -j2 --configfile config/quick.yaml` "
                         "with commit abc123.")
    default = R.provenance_line({**prov, "git_commit": "abc123-dirty"}, "snakemake -j2")
    assert default.endswith("`snakemake -j2` with the sphlab sources of that digest (the "
                            "commit had local changes).")
    assert R.provenance_line({**prov, "git_commit": "none"}, "snakemake -j2").endswith(
        "(no git commit was recorded).")
    assert R.provenance_line(None) == ""


def test_a_figure_file_names_the_code_that_made_it(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    from sphlab import __version__, plotting

    fig = plt.figure()
    plt.plot([0, 1])
    plotting.save(fig, [tmp_path / "f.png", tmp_path / "f.pdf"])
    with Image.open(tmp_path / "f.png") as image:
        software = image.info["Software"]
    assert software.startswith(f"sphlab {__version__} (git ") and "sources sha256" in software
    assert b"/Creator (sphlab " in (tmp_path / "f.pdf").read_bytes()


@pytest.mark.parametrize("has_front, defined", [([False, False], False),
                                                ([True, False], True), ([True, True], True)])
def test_the_front_is_defined_only_where_a_run_has_one(tmp_path, has_front, defined):
    """A dam-break sweep whose columns fill the box (a tank at rest) has no front: the
    report's definitions leave it out; one run with a front keeps it, even when no run
    has a front speed (a short run: too few frames to fit one)."""
    grid = {"mu": {"key": "physics.mu", "values": [0.1, 0.2]}}
    table = pd.DataFrame({"mu": [0.1, 0.2], "point": ["mu~0.1", "mu~0.2"], "status": "ok",
                          "t_end": 3.0, "front_speed": [float("nan")] * 2,
                          "has_front": has_front,
                          "kinetic_end_over_max": [0.0066, 0.0056], "n_fluids": 1})
    sw = {"spec": {"grid": grid, "options": {"metric": "kinetic_end_over_max"}},
          "summary": _csv(tmp_path, table), "scenario": "dam_break"}
    assert ("front" in R._uses(sw)) == defined
    assert ("the **front** x_f" in R.definitions_text([sw])) == defined
