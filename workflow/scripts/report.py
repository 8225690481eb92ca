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
sweeps = []
for entry in sm.params.sweeps:
    entry = dict(entry)
    if "analyses" in entry:
        loaded = {}
        for point, path in entry["analyses"].items():
            with xr.open_dataset(path, decode_times=False) as an:
                loaded[point] = an.load()
        entry["analyses"] = loaded
    sweeps.append(entry)
out = sphlab.report.build_report(sm.input.template, sm.output.md, summary_csv=sm.input.summary,
                                 sweeps=sweeps, settings=sm.params.settings,
                                 sections_dir=Path(sm.input.template).parent / "sections")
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
