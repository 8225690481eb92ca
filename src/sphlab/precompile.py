"""Compile sphlab's numba kernels before the first run, in parallel processes.

numba compiles a kernel the first time it is called and keeps the machine code in its
on-disk cache (``cache=True``: NUMBA_CACHE_DIR, else ``__pycache__`` beside the module).
On a machine that has never run sphlab, the first runs therefore spend about 50 s
compiling, one kernel after another, on one core. :func:`compile_kernels` compiles the
same kernels with the argument types the runs use, in N processes at once, the kernels
that took longest first, so that the first run only loads them.

The argument types come from ``kernel_signatures.json`` beside this module. It is
recorded by ``python -m sphlab.precompile --record``: tiny runs of every scenario and
feature (:data:`RECORD_CASES`), in a subprocess with an empty numba cache, list the
kernels they called, each with its one signature and the seconds it took to compile
(used only to order the work). ``tests/test_precompile.py`` checks that the file still
matches what those runs call. A kernel whose types changed since the recording is
compiled for the recorded types (unused), or skipped with a warning where they no
longer fit it, and compiled again, lazily, by the first run that calls it: slower,
never wrong. The machine code is the same as a lazy compile's
(the same types and options), so records are bit-identical either way.

Command line: ``sphlab compile [--jobs N]`` (see the README); ``python -m
sphlab.precompile --record`` rewrites the signatures.
"""

from __future__ import annotations

import argparse
import importlib
import json
import os
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor, as_completed
from multiprocessing import get_context
from pathlib import Path

SIGNATURES = Path(__file__).with_name("kernel_signatures.json")

# Tiny runs that between them call every kernel: `sphlab run` overrides on the built-in
# defaults (100 particles, 0.02 s, so a few dozen steps).
_TINY = ["particles.n_particles=100", "time.t_end=0.02"]
_TWO_FLUIDS = "fluids=[{name: light, rho0: 1000.0}, {name: heavy, rho0: 1500.0}]"
RECORD_CASES: dict[str, list[str]] = {
    "dam_break": [],
    "dam_break_sparse_box": ["domain={xmin: 0.0, xmax: 1.0, ymin: 0.0, ymax: 0.4}",
                             "dam_break.width=0.1", "dam_break.height=0.2"],
    "two_fluids_number_density": [_TWO_FLUIDS, "physics.density=number_density",
                                  "dam_break.layout=top_bottom"],
    "circle": ["scenario=circle"],
    "balloon_obstacles_forcing": [
        "scenario=balloon", _TWO_FLUIDS, "balloon.balloon_fluid=1",
        "obstacles=[{type: disc, x: 0.45, y: 0.12, r: 0.07}, "
        "{type: polygon, points: [[0.7, 0.0], [0.9, 0.0], [0.8, 0.2]]}]",
        "forcing.shake_amplitude=[3.0, 0.0]", "forcing.shake_frequency=0.8"],
    "jet": ["scenario=jet", "jet.rate=50", "particles.max_particles=200", "jet.buffer=2"],
    "tunnel": ["scenario=tunnel"],
}


class SignatureError(ValueError):
    """kernel_signatures.json is missing, unreadable or names what does not exist."""


# --- argument types <-> JSON ----------------------------------------------------------

def encode_type(ty) -> list:
    """A numba argument type as JSON: ["array", dtype, ndim, layout], ["scalar", dtype] or
    ["tuple", [entry, ...]] (the only kinds sphlab's kernels take). Raises ValueError for
    any other type."""
    from numba.core import types

    if isinstance(ty, types.BaseTuple) and not isinstance(ty, types.BaseNamedTuple):
        return ["tuple", [encode_type(t) for t in ty.types]]
    if isinstance(ty, types.Array):
        if ty.mutable is False or not ty.aligned:
            raise ValueError(f"array type {ty}: only mutable aligned arrays are recorded")
        return ["array", str(ty.dtype), int(ty.ndim), ty.layout]
    if isinstance(ty, (types.Boolean, types.Integer, types.Float)):
        return ["scalar", str(ty)]
    raise ValueError(f"argument type {ty} ({type(ty).__name__}): expected an array, a "
                     "boolean, an integer or a float")


def decode_type(entry: Sequence):
    """The numba type of an :func:`encode_type` entry."""
    import numpy as np
    from numba import from_dtype
    from numba.core import types

    kind, dtype = entry[0], entry[1]
    if kind == "tuple" and len(entry) == 2 and isinstance(entry[1], list):
        return types.Tuple([decode_type(e) for e in entry[1]])  # UniTuple if all alike
    if kind == "scalar" and len(entry) == 2:
        return from_dtype(np.dtype(dtype))
    if kind == "array" and len(entry) == 4:
        return types.Array(from_dtype(np.dtype(dtype)), int(entry[2]), str(entry[3]))
    raise SignatureError(f"argument type {list(entry)!r}: expected ['scalar', dtype], "
                         "['array', dtype, ndim, layout] or ['tuple', [entry, ...]]")


def dispatcher(name: str):
    """The numba dispatcher of ``module:qualname``."""
    module, _, attr = name.partition(":")
    try:
        obj = getattr(importlib.import_module(module), attr)
    except (ImportError, AttributeError) as exc:
        raise SignatureError(f"kernel {name!r}: {exc}") from None
    if not hasattr(obj, "compile") or not hasattr(obj, "py_func"):
        raise SignatureError(f"kernel {name!r} is not a numba dispatcher")
    return obj


def loaded_signatures() -> dict[str, list[list]]:
    """{module:qualname: [encoded signature, ...]} of every sphlab kernel this process has
    compiled or loaded from the cache so far."""
    import gc

    from numba.core.registry import CPUDispatcher

    out = {}
    for obj in gc.get_objects():
        if isinstance(obj, CPUDispatcher) and obj.py_func.__module__.startswith("sphlab"):
            sigs = [[encode_type(t) for t in sig] for sig in obj.signatures]
            if sigs:
                out[f"{obj.py_func.__module__}:{obj.py_func.__qualname__}"] = sigs
    return out


def read_signatures(path: Path = SIGNATURES) -> list[dict]:
    """The recorded kernels: [{"kernel": module:qualname, "args": [...], "seconds": s,
    "nested": bool}], longest compile first. A nested kernel is only ever called from
    other kernels, which compile (and cache) it with themselves."""
    try:
        data = json.loads(Path(path).read_text())
        kernels = data["kernels"]
        entries = [{"kernel": str(k["kernel"]), "args": k["args"],
                    "seconds": float(k["seconds"]), "nested": k["nested"]}
                   for k in kernels]
        for e in entries:
            if not isinstance(e["args"], list) or not all(isinstance(a, list)
                                                          for a in e["args"]):
                raise ValueError(f"kernel {e['kernel']!r}: args: got {e['args']!r}; "
                                 "expected a list of [kind, dtype, ...] lists")
            if not isinstance(e["nested"], bool):
                raise ValueError(f"kernel {e['kernel']!r}: nested: got "
                                 f"{e['nested']!r}; expected true or false")
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise SignatureError(f"{path}: {exc}; expected the file written by "
                             "`python -m sphlab.precompile --record`") from None
    return sorted(entries, key=lambda e: -e["seconds"])


# --- compiling --------------------------------------------------------------------------

def compile_one(kernel: str, args: list) -> tuple[str, float, str]:
    """Compile (or load from numba's cache) one kernel for one signature; returns
    (kernel, seconds, outcome): "compiled", "cached", or "skipped: <why>" when the
    recorded signature no longer fits the kernel (a run then compiles it lazily)."""
    from numba.core import event

    compiled = []

    class _Listener(event.Listener):
        def on_start(self, ev):
            compiled.append(ev.data["dispatcher"])

        def on_end(self, ev):
            pass

    t0 = time.perf_counter()
    try:
        disp = dispatcher(kernel)
        sig = tuple(decode_type(a) for a in args)
        with event.install_listener("numba:compile", _Listener()):
            disp.compile(sig)
    except Exception as exc:  # a stale or bad entry: say which, keep going
        why = " ".join(str(exc).split())[:300]
        return kernel, time.perf_counter() - t0, f"skipped: {why}"
    return kernel, time.perf_counter() - t0, "compiled" if compiled else "cached"


def compile_kernels(entries: list[dict], jobs: int,
                    progress: Callable[[str], None] | None = None) -> list[tuple]:
    """Compile every entry of :func:`read_signatures` that is not nested, in `jobs`
    processes (spawned, so each has numba fresh), longest first: each free process takes
    the next kernel. Returns [(kernel, seconds, outcome)] in completion order (outcome
    as :func:`compile_one`). Interrupted, it stops its processes at once."""
    if not isinstance(jobs, int) or isinstance(jobs, bool) or jobs < 1:
        raise ValueError(f"jobs: got {jobs!r}; expected a positive integer")
    entries = [e for e in entries if not e["nested"]]
    done = []
    pool = ProcessPoolExecutor(max_workers=min(jobs, max(len(entries), 1)),
                               mp_context=get_context("spawn"))
    try:
        futures = [pool.submit(compile_one, e["kernel"], e["args"]) for e in entries]
        for fut in as_completed(futures):
            kernel, seconds, outcome = fut.result()
            done.append((kernel, seconds, outcome))
            if progress is not None:
                how = {"compiled": "compiled", "cached": "loaded from the cache"}.get(
                    outcome, outcome)
                progress(f"[{len(done)}/{len(entries)}] {kernel} {how} in {seconds:.1f} s")
    except BaseException:  # interrupted or a worker died: stop every process now
        # (the executor has no public way to end running tasks before Python 3.14)
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown()
    return done


# --- recording ----------------------------------------------------------------------------

def _record_case(overrides: list[str], out: str) -> dict:
    """In this process: one tiny run, then the kernels it used and their compile times."""
    from numba.core import event

    seconds: dict[str, float] = {}
    started: dict[int, float] = {}
    depth = [0]

    class _Timer(event.Listener):  # top-level compile time of each kernel
        def on_start(self, ev):
            started[id(ev.data["dispatcher"])] = time.perf_counter()
            depth[0] += 1

        def on_end(self, ev):
            d = ev.data["dispatcher"]
            depth[0] -= 1
            name = f"{d.py_func.__module__}:{d.py_func.__qualname__}"
            if depth[0] == 0:
                seconds[name] = seconds.get(name, 0.0) + time.perf_counter() - started[id(d)]

    from sphlab.load import load_config
    from sphlab.runner import simulate

    cfg = load_config(None, [*_TINY, *overrides])
    with event.install_listener("numba:compile", _Timer()):
        simulate(cfg, out)  # an unstable run is written too, and still calls the kernels
    return {"signatures": loaded_signatures(), "seconds": seconds}


def record(path: Path = SIGNATURES, progress: Callable[[str], None] = print) -> list[dict]:
    """Run every :data:`RECORD_CASES` case, one after another, each in a fresh
    interpreter with an empty numba cache of its own (so every kernel it calls is
    compiled there, and one that it calls from Python is compiled from Python: a kernel
    is nested only if no case does), and write the kernels, signatures and compile times
    (the longest of the cases) to `path`."""
    kernels: dict[str, dict] = {}
    with tempfile.TemporaryDirectory(prefix="sphlab-record-") as tmp:
        for case, overrides in RECORD_CASES.items():
            env = dict(os.environ, NUMBA_CACHE_DIR=str(Path(tmp) / f"numba-{case}"))
            env.pop("SPHLAB_SEARCH", None)
            env.pop("SPHLAB_FORCES", None)
            out = Path(tmp) / f"{case}.nc"
            result = subprocess.run(
                [sys.executable, "-m", "sphlab.precompile", "--record-case",
                 json.dumps(overrides), str(out)],
                env=env, capture_output=True, text=True, check=False)
            if result.returncode != 0:
                raise RuntimeError(f"record case {case}: {result.stderr.strip()[-2000:]}")
            found = json.loads(result.stdout.strip().splitlines()[-1])
            for name, sigs in found["signatures"].items():
                if len(sigs) != 1:
                    raise RuntimeError(f"kernel {name}: {len(sigs)} signatures in case "
                                       f"{case}; expected one")
                known = kernels.get(name)
                if known is not None and known["args"] != sigs[0]:
                    raise RuntimeError(f"kernel {name}: other argument types in case {case}")
                entry = kernels.setdefault(name, {"kernel": name, "args": sigs[0],
                                                  "seconds": 0.0, "case": case,
                                                  "nested": True})
                if name in found["seconds"]:  # compiled when called from Python
                    entry["seconds"] = max(entry["seconds"], found["seconds"][name])
                    entry["nested"] = False
            progress(f"{case}: {len(found['signatures'])} kernels")
    entries = sorted(kernels.values(), key=lambda e: -e["seconds"])
    for e in entries:
        e["seconds"] = round(e["seconds"], 2)
    import numba

    data = {"comment": "written by `python -m sphlab.precompile --record`; read by "
                       "sphlab.precompile (argument types of each kernel, and the seconds "
                       "it took to compile, which only orders the work)",
            "numba": numba.__version__, "kernels": entries}
    rows = ",\n".join("  " + json.dumps(e) for e in entries)
    text = (json.dumps({k: v for k, v in data.items() if k != "kernels"}, indent=1)[:-2]
            + ',\n "kernels": [\n' + rows + "\n ]\n}\n")
    json.loads(text)  # the hand-joined layout is valid JSON
    tmp_path = Path(path).with_suffix(".json.tmp")
    tmp_path.write_text(text)
    os.replace(tmp_path, path)
    return entries


def main(argv: list[str] | None = None) -> int:
    """``python -m sphlab.precompile --record``: rewrite the signatures (a developer's
    command; users compile with ``sphlab compile``)."""
    ap = argparse.ArgumentParser(prog="python -m sphlab.precompile",
                                 description=f"Rewrite {SIGNATURES.name} from tiny runs "
                                             "of every scenario (compile the kernels with "
                                             "`sphlab compile`).")
    ap.add_argument("--record", action="store_true", help=f"rewrite {SIGNATURES.name}")
    ap.add_argument("--record-case", nargs=2, metavar=("OVERRIDES_JSON", "OUT"),
                    help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.record_case:
        found = _record_case(json.loads(args.record_case[0]), args.record_case[1])
        print(json.dumps(found))
        return 0
    if not args.record:
        ap.error("nothing to do: give --record (the kernels compile with `sphlab compile`)")
    record()
    return 0


if __name__ == "__main__":
    sys.exit(main())
