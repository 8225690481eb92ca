"""sphlab.pdf: Markdown with a table and relative PNG figures -> PDF (pandoc + Typst)."""

import sys
from pathlib import Path

import numpy as np
import pytest

pypdf = pytest.importorskip("pypdf", reason="pypdf is in the [test] extra")

from sphlab.pdf import (  # noqa: E402
    PdfBuildError,
    PdfEngineUnavailable,
    markdown_to_pdf,
)

FIG_PX = [(400, 300), (500, 400)]  # (width, height) of the two figures


def _png(path: Path, width: int, height: int, seed: int) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(width / 100, height / 100), dpi=100)
    rng = np.random.default_rng(seed)
    ax.plot(np.cumsum(rng.normal(size=50)))
    ax.set_xlabel("t (s)")
    fig.savefig(path, dpi=100)
    plt.close(fig)


@pytest.fixture
def report(tmp_path):
    """results/report/report.md linking ../figures/a.png and ../figures/b.png."""
    figs = tmp_path / "figures"
    figs.mkdir()
    for i, (w, h) in enumerate(FIG_PX):
        _png(figs / f"{'ab'[i]}.png", w, h, i)
    md = tmp_path / "report" / "report.md"
    md.parent.mkdir()
    md.write_text(
        "# Study report\n\nGenerated 2026-12-16 by sphlab 0.1.0.\n\n"
        "## Runs\n\n| run | kappa | status |\n| --- | ---: | --- |\n"
        "| dam | 100 | ok |\n| fast | 100000 | unstable |\n\n"
        "Text with *emphasis*, `code` and a [movie](../movies/dam.mp4).\n\n"
        "![Front position against the experiment](../figures/a.png)\n\n"
        "```{=typst}\n#pagebreak()\n```\n\n"
        "## Energies\n\n![Energy against time](../figures/b.png)\n")
    return md


def test_pdf_has_pages_table_and_both_figures(report, tmp_path):
    pdf = tmp_path / "out" / "report.pdf"
    assert markdown_to_pdf(report, pdf) == pdf
    reader = pypdf.PdfReader(pdf)
    assert len(reader.pages) == 2  # the raw Typst page break splits it in two
    first, second = (page.extract_text() for page in reader.pages)
    for word in ("Study report", "Runs", "kappa", "100000", "unstable",
                 "Front position against the experiment"):
        assert word in first, word
    assert "Energy against time" in second and "Energy against time" not in first
    sizes = [[(im.image.width, im.image.height) for im in page.images]
             for page in reader.pages]
    assert sizes == [[FIG_PX[0]], [FIG_PX[1]]]  # each figure embedded once, unscaled
    # nothing left beside the Markdown or the PDF
    assert sorted(p.name for p in report.parent.iterdir()) == ["report.md"]
    assert sorted(p.name for p in pdf.parent.iterdir()) == ["report.pdf"]


def test_missing_figure_is_a_build_error_and_keeps_the_old_pdf(report, tmp_path):
    pdf = tmp_path / "report.pdf"
    pdf.write_bytes(b"old")
    (tmp_path / "figures" / "b.png").unlink()
    with pytest.raises(PdfBuildError, match="b.png"):
        markdown_to_pdf(report, pdf)
    assert pdf.read_bytes() == b"old"
    assert sorted(p.name for p in report.parent.iterdir()) == ["report.md"]
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


@pytest.mark.parametrize("module", ["typst", "pypandoc"])
def test_missing_engine_says_what_to_install(report, tmp_path, monkeypatch, module):
    monkeypatch.setitem(sys.modules, module, None)  # import now raises ImportError
    pdf = tmp_path / "report.pdf"
    with pytest.raises(PdfEngineUnavailable, match=r"pip install 'sphlab\[pdf\]'"):
        markdown_to_pdf(report, pdf)
    assert not pdf.exists()


def test_bad_arguments(report, tmp_path):
    with pytest.raises(FileNotFoundError, match="nope.md"):
        markdown_to_pdf(tmp_path / "nope.md", tmp_path / "x.pdf")
    with pytest.raises(ValueError, match="must end in .pdf"):
        markdown_to_pdf(report, tmp_path / "x.png")
