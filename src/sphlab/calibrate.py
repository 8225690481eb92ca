"""CPU-dependent choices of code path, made by measurement and cached per CPU.

:func:`choose` returns the code path to use for a named choice: the one an environment
variable forces, else the one measured on this CPU. The measurement runs the first time
a CPU is seen (by the caller's ``measure()``, a fraction of a second) and is cached in a
small JSON file beside numba's cache (:func:`cache_path`), keyed by the CPU model, the
name and features of the CPU that LLVM compiles for, and the numba and llvmlite versions
(:func:`cpu_key`); later processes read the file.

sphlab has two such choices: the neighbour search's way of taking its candidates
(:func:`sphlab.neighbors.search_path`, override ``SPHLAB_SEARCH=block|lut|plain|auto``) and
the forces' way of taking a neighbour list (:func:`sphlab.codepaths.forces_path`, override
``SPHLAB_FORCES=blocks|pairs|auto``); the other kernels are plain numba loops that LLVM
compiles for the host.
``python -m sphlab.calibrate`` prints this CPU's entries.

This module imports nothing of sphlab, so that any module can use it.
"""

from __future__ import annotations

import hashlib
import json
import os
import platform
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path

FILE_NAME = "sphlab_calibration.json"

_memo: dict[tuple[str, str], str] = {}  # (CPU key, name) -> choice, for this process


def cpu_model() -> str:
    """The CPU's model name (/proc/cpuinfo on Linux; platform's answer elsewhere)."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8", errors="replace") as f:
            for line in f:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine() or "unknown"


def llvm_cpu_name() -> str:
    """The CPU numba compiles for: NUMBA_CPU_NAME if set, else LLVM's name of the host CPU
    (``znver3``, ``znver5``, ``skylake-avx512``, ...). Two CPUs of one model name (a
    virtual machine's "AMD EPYC" is Zen 3 on one host and Zen 5 on another) differ here."""
    import llvmlite.binding as llvm
    from numba.core import config

    return config.CPU_NAME or llvm.get_host_cpu_name()


def machine_name() -> str:
    """The CPU as benchmark results name it: its model and the CPU LLVM compiles for,
    e.g. 'AMD EPYC, LLVM znver5'."""
    return f"{cpu_model()}, LLVM {llvm_cpu_name()}"


def machine_slug() -> str:
    """:func:`machine_name` as a file-name part, e.g. 'amd_epyc_znver5': one set of
    benchmark results per CPU, also for CPUs that share a model name."""
    import re

    model = re.sub(r"[^A-Za-z0-9]+", "_", cpu_model()).strip("_").lower()[:60]
    llvm_name = re.sub(r"[^A-Za-z0-9]+", "_", llvm_cpu_name()).strip("_").lower()
    return f"{model}_{llvm_name}"


def cpu_key() -> str:
    """What the choice depends on: the CPU model, the CPU numba compiles for (LLVM's host
    name and features, or NUMBA_CPU_NAME / NUMBA_CPU_FEATURES), numba and llvmlite."""
    import llvmlite
    import llvmlite.binding as llvm
    import numba
    from numba.core import config

    name = llvm_cpu_name()
    features = config.CPU_FEATURES
    if features is None:
        features = llvm.get_host_cpu_features().flatten()
    digest = hashlib.sha256(",".join(sorted(features.split(","))).encode()).hexdigest()[:12]
    return (f"{cpu_model()} | llvm cpu {name} features {digest} | numba {numba.__version__}"
            f" | llvmlite {llvmlite.__version__}")


def cache_path() -> Path:
    """The calibration file, beside numba's cache: in NUMBA_CACHE_DIR if set, else in
    sphlab's own __pycache__ (where numba keeps the compiled kernels), else, if that is
    not writable, in the user's cache directory."""
    from numba.core import config

    if config.CACHE_DIR:
        return Path(config.CACHE_DIR) / FILE_NAME
    here = Path(__file__).resolve().parent / "__pycache__"
    try:
        here.mkdir(exist_ok=True)
        if os.access(here, os.W_OK):
            return here / FILE_NAME
    except OSError:
        pass
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "sphlab" / FILE_NAME


def _read(path: Path) -> dict:
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return {}
    return data if isinstance(data, dict) else {}


def _write(path: Path, key: str, name: str, entry: dict) -> None:
    """Set the entry of choice ``name`` for CPU ``key`` (all else kept); atomic (temp file
    + rename), so runs starting together never read a half-written file. Failure to write
    is not an error: the next process measures again."""
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        data = _read(path)
        if not isinstance(data.get(key), dict):
            data[key] = {}
        data[key][name] = entry
        fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            json.dump(data, f, indent=1, sort_keys=True)
        os.replace(tmp, path)
    except OSError:
        pass


def setting(env: str, choices: tuple[str, ...]) -> str:
    """The environment variable ``env``: one of ``choices`` or 'auto' (also when unset
    or empty). Raises ValueError naming the variable, its value and the choices."""
    raw = os.environ.get(env, "auto")
    value = raw.strip().lower() or "auto"
    if value != "auto" and value not in choices:
        raise ValueError(f"{env}: got {raw!r}; expected {', '.join(choices)} or auto")
    return value


def choose(name: str, choices: tuple[str, ...], measure: Callable[[], dict],
           env: str) -> str:
    """The code path ``name`` for this CPU, one of ``choices``.

    The environment variable ``env`` wins when set to one of them (``auto`` or unset:
    measure). Else the entry of this CPU (:func:`cpu_key`) in the cache file
    (:func:`cache_path`), or, if there is none (or it is broken, or it chose among other
    choices than these), ``measure()``, which returns {"choice": one of choices, ...any
    numbers worth keeping}; its result is cached for the next process with the choices
    it chose among. Remembered in this process too.
    """
    value = setting(env, choices)
    if value != "auto":
        return value
    key = cpu_key()
    if (key, name) not in _memo:
        path = cache_path()
        entry = _read(path).get(key, {})
        got = entry.get(name) if isinstance(entry, dict) else None
        if not (isinstance(got, dict) and got.get("choice") in choices
                and got.get("choices") == list(choices)):
            got = measure()
            if got.get("choice") not in choices:
                raise ValueError(f"measuring {name!r} chose {got.get('choice')!r}; "
                                 f"expected one of {', '.join(choices)}")
            got = {**got, "choices": list(choices)}
            _write(path, key, name, got)
        _memo[key, name] = got["choice"]
    return _memo[key, name]


def time_paths(calls: dict[str, Callable[[], object]], rounds: int, repeats: int) -> dict:
    """Time each code path's call on one thread (on a shared machine two threads wait on
    each other's time slices: measured 4x noisier), in ``rounds`` interleaved rounds of
    ``repeats`` calls, best of each; the caller has compiled (and warmed up) the calls.
    Returns {"choice": the fastest path, "<path>_s": its best seconds a call, "threads":
    1, "measured": the UTC time}."""
    import time

    import numba

    best = {path: float("inf") for path in calls}
    threads = numba.get_num_threads()
    numba.set_num_threads(1)
    try:
        for _ in range(rounds):
            for path, call in calls.items():
                t0 = time.perf_counter()
                for _ in range(repeats):
                    call()
                best[path] = min(best[path], (time.perf_counter() - t0) / repeats)
    finally:
        numba.set_num_threads(threads)
    return {"choice": min(best, key=best.__getitem__),
            **{f"{path}_s": seconds for path, seconds in best.items()}, "threads": 1,
            "measured": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime())}


def main(argv=None) -> int:
    import argparse

    ap = argparse.ArgumentParser(prog="python -m sphlab.calibrate",
                                 description="Show this CPU's measured choices of code path "
                                 "(delete the file to measure again).")
    ap.parse_args(argv)
    key, path = cpu_key(), cache_path()
    print(json.dumps({"key": key, "file": str(path), "choices": _read(path).get(key, {})},
                     indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
