"""report rule: fill report/template.md from the analysis outputs; PDF where possible."""

import shutil
import subprocess
import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import xarray as xr  # noqa: E402

import sphlab  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)
mixing = {}
for point, path in zip(sm.params.points, sm.input.mixing_analyses):
    with xr.open_dataset(path, decode_times=False) as an:
        mixing[point] = an.load()
out = sphlab.report.build_report(
    sm.input.template, sm.output.md, summary_csv=sm.input.summary,
    kappa_mu_csv=sm.input.kappa_mu, beta_csv=sm.input.beta, mixing_csv=sm.input.mixing,
    circle_csv=sm.input.circle,
    validation_csv=sm.input.validation, mixing_analyses=mixing, settings=sm.params.settings)
print(f"wrote {out}")
if shutil.which("pandoc") and shutil.which("pdflatex"):
    pdf = Path(sm.output.md).with_suffix(".pdf")
    proc = subprocess.run(["pandoc", Path(sm.output.md).name, "-o", pdf.name,
                           "--resource-path", "."], cwd=Path(sm.output.md).parent,
                          capture_output=True, text=True)
    print(proc.stdout, proc.stderr)
    print("pdf:", "written" if proc.returncode == 0 else f"failed ({proc.returncode})")
else:
    print("pdf: skipped (pandoc and pdflatex are not both installed)")
