#!/usr/bin/env bash
# Set up (first time only) and run the main job: the default dam break, written to
# results/runs/dam_break.nc and summarized. Extra arguments go to `sphlab run`
# (e.g. --set physics.kappa=300).
set -euo pipefail
cd "$(dirname "$0")"
bash scripts/bootstrap.sh
mkdir -p results/runs
set +e
.venv/bin/sphlab run config/scenarios/dam_break.yaml -o results/runs/dam_break.nc "$@"
code=$?
set -e
if [ -f results/runs/dam_break.nc ]; then
  .venv/bin/sphlab info results/runs/dam_break.nc
fi
exit "$code"
