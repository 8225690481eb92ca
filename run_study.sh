#!/usr/bin/env bash
# Set up (first time only) and run the whole study: `snakemake -j2` in the repo root
# (sweeps -> netCDF runs -> analysis -> figures, movies -> results/report/report.md).
# Extra arguments go to snakemake, e.g. `./run_study.sh --configfile config/quick.yaml`.
set -euo pipefail
cd "$(dirname "$0")"
bash scripts/bootstrap.sh
exec .venv/bin/snakemake -j2 "$@"
