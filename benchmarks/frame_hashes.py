"""SHA-256 of every frame variable of a few short runs: the proof that a change to the
search (or its choice of path) left the results bit-identical.

    PYTHONPATH=src python benchmarks/frame_hashes.py [--out hashes.json]

Each case is one `sphlab.simulate` call into a temporary file; every variable of the
record that has a particle axis (positions, velocities, densities, ...) is hashed as raw
bytes. Compare the JSON printed by two checkouts (same machine, same thread count).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import sys
import tempfile
from pathlib import Path

CASES = {
    "dam_break_2500": (None, ["time.t_end=0.1"]),
    "dam_break_10k": (None, ["particles.n_particles=10000", "time.t_end=0.03"]),
    "martin_moyce_4m": (None, ["domain.xmax=4.0", "domain.ymax=4.0", "dam_break.width=1.0",
                               "dam_break.height=2.0", "physics.kappa=5000",
                               "particles.n_particles=2300", "time.t_end=0.1"]),
    # the validation sweep's box (1 m x 0.4 m, a = 0.1 m): 12 bins a particle
    "martin_moyce_validation_8k": (None, ["domain.xmax=1.0", "domain.ymax=0.4",
                                          "dam_break.width=0.1", "dam_break.height=0.2",
                                          "physics.kappa=1000.0", "particles.n_particles=8000",
                                          "time.t_end=0.03"]),
}


def _scenario_cases(root: Path) -> dict:
    out = {}
    for name in ("tunnel", "circle", "jet", "balloon"):
        path = root / "config" / "scenarios" / f"{name}.yaml"
        if path.exists():
            out[name] = (str(path), ["time.t_end=0.02"])
    return out


def frame_hashes(cases: dict) -> dict:
    import netCDF4
    import numpy as np

    import sphlab

    result = {}
    with tempfile.TemporaryDirectory() as tmp:
        for name, (path, sets) in cases.items():
            out = Path(tmp) / f"{name}.nc"
            sphlab.simulate(sphlab.load_config(path, sets), out)
            with netCDF4.Dataset(out) as ds:
                digests = {}
                for var in sorted(ds.variables):
                    v = ds.variables[var]
                    if "particle" not in v.dimensions:
                        continue
                    v.set_auto_mask(False)
                    data = np.ascontiguousarray(v[...])
                    digests[var] = hashlib.sha256(data.tobytes()).hexdigest()[:16]
            result[name] = digests
    return result


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--root", default=str(Path(__file__).resolve().parents[1]),
                    help="repository whose config/scenarios to use")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    cases = {**CASES, **_scenario_cases(Path(args.root))}
    text = json.dumps(frame_hashes(cases), indent=1, sort_keys=True)
    if args.out:
        Path(args.out).write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
