"""sphlab.precompile / `sphlab compile`: the recorded signatures are what runs call, and
compiling from them fills numba's cache for the next process."""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from numba.core import types

from sphlab import precompile
from sphlab.precompile import (
    SignatureError,
    compile_kernels,
    decode_type,
    encode_type,
    read_signatures,
)

_RUN_CASES = """
import json, sys
from sphlab.precompile import RECORD_CASES, _record_case, loaded_signatures
for i, overrides in enumerate(RECORD_CASES.values()):
    _record_case(overrides, sys.argv[1] + f"/case{i}.nc")
print(json.dumps(loaded_signatures()))
"""


def test_the_recorded_signatures_are_what_tiny_runs_of_every_case_call(tmp_path):
    proc = subprocess.run([sys.executable, "-c", _RUN_CASES, str(tmp_path)],
                          capture_output=True, text=True, check=True)
    live = json.loads(proc.stdout.strip().splitlines()[-1])
    recorded = {e["kernel"]: e for e in read_signatures()}
    hint = "stale: rewrite it with `python -m sphlab.precompile --record`"
    # a kernel called only from other kernels (nested) has a signature of its own only
    # when it was compiled in this process; from the cache its callers bring it along
    called = {name for name, e in recorded.items() if not e["nested"]}
    assert called <= set(live), f"not called by the runs: {called - set(live)}; {hint}"
    assert set(live) <= set(recorded), f"not recorded: {set(live) - set(recorded)}; {hint}"
    for name, sigs in live.items():
        assert sigs == [recorded[name]["args"]], f"{name}: {hint}"
    assert "sphlab.neighbors:_collect_neighbors" in called
    assert "sphlab.physics:density_constants" not in called


@pytest.mark.parametrize("ty", [
    types.float64, types.int64, types.uint32, types.boolean, types.int8,
    types.Array(types.float64, 1, "C"), types.Array(types.float64, 2, "C"),
    types.Array(types.boolean, 1, "C"), types.Array(types.uint32, 1, "C"),
    types.UniTuple(types.Array(types.float64, 1, "C"), 3),
    types.Tuple([types.Array(types.float64, 1, "C"), types.Array(types.int8, 1, "C")]),
])
def test_argument_types_round_trip_through_json(ty):
    entry = encode_type(ty)
    assert decode_type(json.loads(json.dumps(entry))) == ty


def test_other_argument_types_are_refused_by_name():
    with pytest.raises(ValueError, match="readonly|mutable"):
        encode_type(types.Array(types.float64, 1, "C", readonly=True))
    with pytest.raises(ValueError, match="expected an array"):
        encode_type(types.complex128)
    with pytest.raises(ValueError, match="expected an array"):  # inside a tuple too
        encode_type(types.Tuple([types.float64, types.unicode_type]))
    with pytest.raises(SignatureError, match=r"\['tuple', 'float64'\]"):
        decode_type(["tuple", "float64"])


def test_a_bad_signature_file_is_refused_naming_it(tmp_path):
    bad = tmp_path / "kernel_signatures.json"
    bad.write_text('{"kernels": [{"kernel": "sphlab.grid:bin_index"}]}')
    with pytest.raises(SignatureError, match="kernel_signatures.json.*'args'.*--record"):
        read_signatures(bad)
    bad.write_text("not json")
    with pytest.raises(SignatureError, match="kernel_signatures.json"):
        read_signatures(bad)
    with pytest.raises(SignatureError, match="no_such_kernel"):
        precompile.dispatcher("sphlab.grid:no_such_kernel")
    with pytest.raises(SignatureError, match="not a numba dispatcher"):
        precompile.dispatcher("sphlab.grid:make_grid")


def test_jobs_must_be_a_positive_integer():
    for jobs in (0, -1, 1.5, True):
        with pytest.raises(ValueError, match="jobs: got"):
            compile_kernels([], jobs)


def test_the_cli_refuses_zero_jobs():
    proc = subprocess.run([sys.executable, "-m", "sphlab", "compile", "--jobs", "0"],
                          capture_output=True, text=True)
    assert proc.returncode == 2 and "--jobs" in proc.stderr and "0" in proc.stderr


_COMPILE_SOME = """
import json, sys
from sphlab.precompile import compile_kernels, read_signatures
names = sys.argv[1].split(",")
entries = [e for e in read_signatures() if e["kernel"] in names]
print(json.dumps(compile_kernels(entries, 2)))
"""

_CALL = """
import json
import numpy as np
from numba.core import event
from sphlab.grid import bin_index, counting_sort
compiled = []
class L(event.Listener):
    def on_start(self, ev): compiled.append(ev.data["dispatcher"].py_func.__name__)
    def on_end(self, ev): pass
x = np.array([0.9, 0.1, 0.5, 0.9, 0.1]); y = np.full(5, 0.5)
bins = np.empty(5, dtype=np.uint32)
start = np.empty(5, dtype=np.int64); order = np.empty(5, dtype=np.int64)
out = np.empty(5, dtype=np.uint32)
with event.install_listener("numba:compile", L()):
    bin_index(x, y, 0.0, 1.0, 1 / 3, 1.0, 3, 1, bins)
    counting_sort(bins, 3, start, order, out)
print(json.dumps({"compiled": compiled, "sorted": out.tolist()}))
"""


def test_compiling_in_two_processes_fills_the_cache_of_the_next_process(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"))
    names = "sphlab.grid:bin_index,sphlab.grid:counting_sort"

    def run(code, *args):
        proc = subprocess.run([sys.executable, "-c", code, *args], env=env,
                              capture_output=True, text=True, check=True)
        return json.loads(proc.stdout.strip().splitlines()[-1])

    first = run(_COMPILE_SOME, names)
    assert sorted(k for k, _, _ in first) == sorted(names.split(","))
    assert all(o == "compiled" for _, _, o in first)  # the cache was empty
    again = run(_COMPILE_SOME, names)
    assert all(o == "cached" for _, _, o in again)  # loaded, not compiled
    called = run(_CALL)
    assert called["compiled"] == []  # the kernels a run calls came from the cache
    assert called["sorted"] == np.sort([2, 0, 1, 2, 0]).tolist()


def test_a_stale_entry_is_skipped_naming_it_and_the_rest_compile():
    good = next(e for e in read_signatures() if e["kernel"] == "sphlab.grid:bin_index")
    entries = [{"kernel": "sphlab.grid:no_such_kernel", "args": [], "seconds": 2.0,
                "nested": False},
               {**good, "kernel": "sphlab.grid:counting_sort", "seconds": 1.5},  # wrong args
               good]
    done = {k: o for k, _, o in compile_kernels(entries, 1)}
    assert done["sphlab.grid:no_such_kernel"].startswith("skipped: ")
    assert "no_such_kernel" in done["sphlab.grid:no_such_kernel"]
    assert done["sphlab.grid:counting_sort"].startswith("skipped: ")
    assert done["sphlab.grid:bin_index"] in ("compiled", "cached")


def test_entries_of_the_wrong_shape_are_refused(tmp_path):
    bad = tmp_path / "kernel_signatures.json"
    for row, what in [('"args": "abc", "nested": false', "args: got 'abc'"),
                      ('"args": [], "nested": "false"', "nested: got 'false'")]:
        bad.write_text('{"kernels": [{"kernel": "sphlab.grid:bin_index", "seconds": 1, '
                       + row + "}]}")
        with pytest.raises(SignatureError, match=what):
            read_signatures(bad)
