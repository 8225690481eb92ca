"""The quick study end to end (config/quick.yaml), and config validation of the workflow."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import xarray as xr
import yaml

import sphlab
from sphlab import study as S

ROOT = Path(__file__).resolve().parents[2]


def _snakemake():
    exe = shutil.which("snakemake") or str(Path(sys.executable).parent / "snakemake")
    if not os.path.exists(exe):
        pytest.fail("snakemake is not installed (it is in the [workflow] extra)")
    return exe


@pytest.fixture(scope="module")
def quick_study(tmp_path_factory):
    """The quick study as a user runs it: its runs go through a warm server
    (SPHLAB_SERVER=auto, in a server directory of its own, stopped afterwards)."""
    base = tmp_path_factory.mktemp("study")
    results = base / "results"
    env = {**os.environ, "SPHLAB_SERVER": "auto", "SPHLAB_SERVER_DIR": str(base / "servers")}
    cmd = [_snakemake(), "-j2", "--configfile", "config/quick.yaml", "--config",
           f"results={results}", "--nolock", "--quiet", "all"]
    try:
        proc = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, env=env)
        assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
        yield results
    finally:
        subprocess.run([sys.executable, "-m", "sphlab", "server", "stop"], env=env,
                       capture_output=True, timeout=60)


def test_runs_went_through_warm_servers(quick_study):
    """The first simulation starts a server, which the later ones of its environment
    use (Snakemake gives each job OMP_NUM_THREADS and the like by its threads: every
    simulation of the quick study has one)."""
    logs = list((quick_study.parent / "servers").glob("*.log"))
    assert len(logs) == 1, [p.read_text() for p in logs]
    text = "\n".join(p.read_text() for p in logs)
    served = [line for line in text.splitlines() if "] run " in line]
    assert served, text
    assert all(" exit 0 " in line or " exit 3 " in line for line in served), text
    assert "refused" not in text and "failed" not in text, text


def _quick_config():
    return yaml.safe_load((ROOT / "config" / "quick.yaml").read_text())


def test_every_run_is_a_readable_record(quick_study):
    cfg = _quick_config()
    n = 0
    for sweep, spec in cfg["sweeps"].items():
        files = sorted((quick_study / "runs" / sweep).rglob("*.nc"))
        expected = 1
        for g in spec["grid"].values():
            expected *= len(g["values"])
        assert len(files) == expected, sweep
        for f in files:
            with sphlab.open_run(f) as ds:
                assert ds.attrs["status"] in ("ok", "unstable")
                assert ds.sizes["time"] >= 2
            n += 1
    assert n >= 10


def test_analysis_tables_and_sweep_datasets(quick_study):
    import pandas as pd

    summary = pd.read_csv(quick_study / "analysis" / "summary.csv")
    for col in ("sweep", "status", "front_speed", "max_compression", "energy_ratio_end",
                "mixing_end"):
        assert col in summary.columns
    assert set(summary["sweep"]) == set(_quick_config()["sweeps"])
    with xr.open_dataset(quick_study / "analysis" / "kappa_mu" / "sweep.nc",
                         decode_times=False) as sw:
        assert {"kappa", "mu", "frame"} <= set(sw["kinetic"].dims)
        assert sw.sizes["kappa"] == 2 and sw.sizes["mu"] == 2
        assert sw["kinetic"].attrs["units"] == "J m-1" and sw["time"].attrs["units"] == "s"
        # the swept coordinates carry their config keys' units (the study gives none)
        assert sw["kappa"].attrs["units"] == "m2 s-2" and sw["mu"].attrs["units"] == "Pa s"
        ok = sw["status"] == "ok"
        # a run that finished has a value at every one of its frames: no gaps from the
        # failure times of the unstable runs
        for k in sw["kappa"].values:
            for m in sw["mu"].values:
                one = sw.sel(kappa=k, mu=m)
                if bool(ok.sel(kappa=k, mu=m)):
                    n = int(np.isfinite(one["time"]).sum())
                    assert np.isfinite(one["kinetic"].values[:n]).all()
        assert (~ok).any() and ok.any()
    val = pd.read_csv(quick_study / "analysis" / "resolution" / "validation.csv")
    assert {"rms_Z_raw", "rms_Z_shifted", "rms_H_raw", "rms_H_shifted"} <= set(val.columns)


def test_figures_movies_and_report(quick_study):
    figs = quick_study / "figures"
    for sweep, spec in _quick_config()["sweeps"].items():
        for fig in S.figures_of(spec):
            for ext in ("png", "pdf"):
                assert (figs / sweep / f"{fig.name}.{ext}").stat().st_size > 1000
    expected = 0
    for spec in _quick_config()["sweeps"].values():
        n_points = 1
        for g in spec["grid"].values():
            n_points *= len(g["values"])
        expected += n_points if spec["movie"] == "all" else len(spec["movie"])
    movies = list((quick_study / "movies").rglob("*.mp4"))
    assert len(movies) == expected and all(m.stat().st_size > 1000 for m in movies)
    assert len(list((quick_study / "movies").rglob("*.gif"))) == expected
    report = quick_study / "report" / "report.md"
    cited = sphlab.report.cited_figures(report)
    assert len(cited) >= 10
    for rel in cited:
        assert (report.parent / rel).exists(), rel
    # every study figure is cited by the report, each under its own sweep
    for png in figs.glob("*/*.png"):
        rel = f"{png.parent.name}/{png.name}"
        assert any(c.endswith(rel) for c in cited), rel
    # one section per sweep
    text = report.read_text()
    for sweep in _quick_config()["sweeps"]:
        assert f"(sweep `{sweep}`)" in text, sweep
    assert "$" not in report.read_text().replace("$^", "")
    # header: date, version, commit; counts in words; movies linked from their sections
    assert "Made 20" in text and f"sphlab {sphlab.__version__}" in text and "commit " in text
    assert not re.search(r"\b1 runs\b", text)
    for mp4 in movies:
        assert f"../movies/{mp4.relative_to(quick_study / 'movies').as_posix()}" in text, mp4
    # the PDF (pandoc -> Typst, from the package index): opens, has the pages and figures
    import pypdf

    pdf = pypdf.PdfReader(report.with_suffix(".pdf"))
    assert len(pdf.pages) >= 5
    images = sum(len(page.images) for page in pdf.pages)
    assert images >= len(set(cited)), (images, len(set(cited)))
    assert "sphlab study report" in pdf.pages[0].extract_text()
    # the study it comes from, and every figure with the parameters of its runs
    assert "`config/quick.yaml` (The quick study" in text
    for caption in re.findall(r"!\[([^\]]*)\]\(", text):
        assert "N = " in caption and "t_end = " in caption, caption
    # no formula of the Markdown reaches the PDF as a superscript or subscript
    from sphlab.pdf import _markdown_to_typst

    typst = _markdown_to_typst(report)
    assert "#super[" not in typst and "#sub[" not in typst


def test_html_report_entries_have_their_own_caption_and_labels(quick_study, tmp_path):
    """`snakemake --report`: every figure is an entry of its own, captioned from its
    kind's Figure and labelled by sweep and figure (the captions are written by the
    sweep's figure job)."""
    import json
    import zipfile

    out = tmp_path / "report.zip"
    proc = subprocess.run([_snakemake(), "--configfile", "config/quick.yaml", "--config",
                           f"results={quick_study}", "--nolock", "--report", str(out)],
                          cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    with zipfile.ZipFile(out) as z:
        html = z.read(next(n for n in z.namelist() if n.endswith("report.html"))).decode()
    for sweep, spec in _quick_config()["sweeps"].items():
        kind = S.kind_of(spec).name
        for fig in S.figures_of(spec):
            labels = json.dumps({"sweep": sweep, "figure": fig.name})
            assert html.count(labels) == 1, (sweep, fig.name)  # one entry, its own
            caption = re.search(r'"caption": "(.*?)", "mime_type"',
                                html[html.index(labels):]).group(1)
            assert " ".join(fig.caption.split()[:6]) in caption, (sweep, fig.name, caption)
            assert f">{sweep}</tt>" in caption and f">{kind}</tt>" in caption, caption
        run_fig = S.kind_of(spec).run_figure
        for point in S.points(spec) if run_fig else []:  # e.g. each validation run
            labels = json.dumps({"sweep": sweep, "figure": run_fig.name, "point": point})
            assert html.count(labels) == 1, (sweep, point)
            caption = re.search(r'"caption": "(.*?)", "mime_type"',
                                html[html.index(labels):]).group(1)
            assert " ".join(run_fig.caption.split()[:6]) in caption, caption
            assert f">{point}</tt>" in caption, caption


@pytest.mark.parametrize(
    "patch, key",
    [("threads: {particles_per_thread: 0}\n", "particles_per_thread"),
     ("movies: {fps: 20, max_frames: 120, speed: 3}\n", "speed"),
     ("experiment: {surge: a.csv, height: b.csv, gate_shift_T: -1}\n", "gate_shift_T"),
     ("job_resources: {particle_steps_per_second: 0}\n", "particle_steps_per_second"),
     ("job_resources: {max_runtime: 0.5}\n", "max_runtime"),
     ("job_resources: {memory: 4000}\n", "memory")],
)
def test_bad_study_config_is_rejected_naming_the_key(tmp_path, patch, key):
    bad = tmp_path / "bad.yaml"
    bad.write_text(patch)
    proc = subprocess.run([_snakemake(), "-n", "--configfile", str(bad), "--nolock"],
                          cwd=ROOT, capture_output=True, text=True)
    assert proc.returncode != 0
    assert key in (proc.stdout + proc.stderr)
