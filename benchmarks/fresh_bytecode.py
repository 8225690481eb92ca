"""Byte code of the sources a benchmark times whole commands of, compiled first.

An editable install leaves ``src/`` without byte code, and where
``PYTHONDONTWRITEBYTECODE`` is set (it is on the machines these benchmarks ran on) no
process writes it: every command would compile the sphlab modules changed since the last
``scripts/bootstrap.sh`` again, and a start-up figure would include that. The benchmarks
compile the sources first, as ``scripts/bootstrap.sh`` does before the tests and the study.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path


def compile_sources(src: str | Path) -> None:
    """Write the byte code of every module under ``src`` that is missing or out of date
    (``python -m compileall``: what bootstrap runs); exit naming ``src`` if it fails."""
    proc = subprocess.run([sys.executable, "-m", "compileall", "-q", str(src)],
                          stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    if proc.returncode != 0:
        raise SystemExit(f"compiling the byte code of {src} failed:\n{proc.stdout[-3000:]}")
