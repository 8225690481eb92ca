#!/usr/bin/env bash
# Create .venv (Python >= 3.11) and install sphlab with its test and workflow extras, once.
# Re-runs the install only when pyproject.toml changes. Used by run_study.sh,
# run_tests.sh and .ci/run.
set -euo pipefail
cd "$(dirname "$0")/.."
PY="${PYTHON:-}"
if [ -z "$PY" ]; then
  for cand in python3.11 python3.12 python3.13 python3; do
    if command -v "$cand" >/dev/null 2>&1 && "$cand" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then
      PY="$cand"; break
    fi
  done
fi
if [ -z "$PY" ]; then
  echo "bootstrap: no Python >= 3.11 found (set PYTHON=/path/to/python3.11)" >&2
  exit 1
fi
if [ ! -x .venv/bin/python ]; then
  echo "bootstrap: creating .venv with $PY" >&2
  "$PY" -m venv .venv
fi
stamp=.venv/.sphlab-installed
want="$(sha256sum pyproject.toml | cut -d' ' -f1)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "bootstrap: installing sphlab and its dependencies into .venv" >&2
  .venv/bin/python -m pip install --quiet --upgrade pip >&2
  .venv/bin/python -m pip install --quiet -e '.[test,workflow]' >&2
  echo "$want" > "$stamp"
fi
# The editable install leaves src/ without byte code, and where PYTHONDONTWRITEBYTECODE
# is set no process writes it: every job would compile sphlab's modules again (0.3-0.4 s
# each). Compile what changed since the last call (quick when nothing did).
.venv/bin/python -m compileall -q src || { echo "bootstrap: compiling src/ failed (above)" >&2; exit 1; }
