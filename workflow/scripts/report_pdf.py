"""report_pdf rule: the Markdown report -> PDF (sphlab.pdf: pandoc -> Typst -> typst)."""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(snakemake.scriptdir)))  # noqa: F821
from _log import redirect  # noqa: E402

import sphlab  # noqa: E402

sm = snakemake  # noqa: F821
redirect(sm)
print(f"wrote {sphlab.pdf.markdown_to_pdf(sm.input.md, sm.output[0])}")
