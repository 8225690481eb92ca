"""Markdown report -> PDF with packages from the package index only: pandoc -> Typst -> PDF.

:func:`markdown_to_pdf` converts a Markdown file (pandoc's Markdown: headings, pipe
tables, emphasis, links, ``![caption](relative/path.png)`` figures) to PDF in two steps:

1. pandoc writes Typst markup (``pandoc -t typst --standalone``), using the pandoc that
   the ``pypandoc-binary`` wheel ships (or a pandoc on PATH via ``pypandoc``);
2. the Typst compiler of the ``typst`` wheel (Python binding) typesets it to PDF, with
   its embedded fonts (no system fonts or TeX needed).

Why this pair: both install with pip on Linux, macOS and Windows (``pip install
sphlab[pdf]``), need no network at run time, and together take about 0.5 s for a
report; LaTeX would need a TeX distribution from the system (~200 MB of Debian
packages, not installable from the index). Figures are referenced by paths relative to
the Markdown file, exactly as in the Markdown; the Typst file is written next to the
Markdown (a hidden temporary name, removed afterwards) so those paths resolve, and the
Typst project root is the file system root so that ``../figures/x.png`` is allowed.

Errors: :class:`PdfEngineUnavailable` when pandoc or Typst cannot be found or started
(the message says what to install); :class:`PdfBuildError` when they run but fail (a
missing image, bad markup), with the engine's message. The PDF is written to a
temporary file next to the target and renamed when complete, so a failure never leaves
a partial PDF behind (an older PDF at the target stays as it was).
"""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

INSTALL_HINT = "install them with: pip install 'sphlab[pdf]' (pypandoc-binary and typst)"


class PdfError(Exception):
    """The PDF could not be made."""


class PdfEngineUnavailable(PdfError):
    """pandoc or the Typst compiler is not installed or cannot run."""


class PdfBuildError(PdfError):
    """pandoc or Typst ran but failed on this document."""


def _markdown_to_typst(md_path: Path) -> str:
    try:
        import pypandoc
    except ImportError as exc:
        raise PdfEngineUnavailable(f"no pandoc: the pypandoc package is missing; "
                                   f"{INSTALL_HINT}") from exc
    try:
        pypandoc.get_pandoc_version()
    except OSError as exc:  # pypandoc raises OSError when it finds no pandoc binary
        raise PdfEngineUnavailable(f"no pandoc binary found ({exc}); {INSTALL_HINT}") from exc
    try:
        return pypandoc.convert_file(str(md_path), "typst", format="markdown",
                                     extra_args=["--standalone"])
    except (RuntimeError, OSError) as exc:
        raise PdfBuildError(f"pandoc could not convert {str(md_path)!r} to Typst: "
                            f"{str(exc).strip()}") from exc


def _typst_module():
    try:
        import typst
    except ImportError as exc:
        raise PdfEngineUnavailable(f"no Typst compiler: the typst package is missing; "
                                   f"{INSTALL_HINT}") from exc
    return typst


def check_engines() -> None:
    """Raise :class:`PdfEngineUnavailable` unless pandoc and Typst can both run."""
    try:
        import pypandoc

        pypandoc.get_pandoc_version()
    except (ImportError, OSError) as exc:
        raise PdfEngineUnavailable(f"no pandoc ({exc}); {INSTALL_HINT}") from exc
    _typst_module()


def markdown_to_pdf(md_path: str | os.PathLike, pdf_path: str | os.PathLike) -> Path:
    """Convert the Markdown file ``md_path`` (with figures linked by relative paths) to
    the PDF ``pdf_path``, atomically; return ``pdf_path``.

    Raises :class:`PdfEngineUnavailable` if pandoc or Typst is missing,
    :class:`PdfBuildError` if either fails (e.g. a linked image does not exist), and
    ``FileNotFoundError`` if ``md_path`` does not exist.
    """
    from sphlab.io import write_atomically

    md_path = Path(md_path).resolve()
    pdf_path = Path(pdf_path)
    if not md_path.is_file():
        raise FileNotFoundError(f"no such Markdown file: {str(md_path)!r}")
    if pdf_path.suffix.lower() != ".pdf":
        raise ValueError(f"PDF path {str(pdf_path)!r} must end in .pdf")
    typst = _typst_module()  # fail on a missing engine before any work
    source = _markdown_to_typst(md_path)
    fd, typ = tempfile.mkstemp(prefix=f".{md_path.stem}.", suffix=".typ", dir=md_path.parent)
    typ = Path(typ)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(source)

        def compile_to(tmp: Path) -> None:
            try:
                typst.compile(str(typ), output=str(tmp), format="pdf",
                              root=md_path.anchor or "/")
            except RuntimeError as exc:  # typst.TypstError derives from RuntimeError
                message = getattr(exc, "message", None) or str(exc)
                raise PdfBuildError(f"Typst could not typeset {str(md_path)!r}: "
                                    f"{message.strip()}") from exc

        return write_atomically(pdf_path, compile_to, suffix=".pdf")
    finally:
        typ.unlink(missing_ok=True)
