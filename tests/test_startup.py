"""Start-up of `sphlab run`: what it loads (not how long it takes: the machine is shared)."""

import os
import subprocess
import sys
import textwrap

_PROBE = """
import sys
from sphlab.cli import main
code = main(sys.argv[1:])
print("RESULT", code, "scipy.linalg" in sys.modules, "numba.np.arraymath" in sys.modules,
      file=sys.stderr)
"""


def _probe(args):
    proc = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True,
                          text=True, check=True)
    line = [w for w in proc.stderr.splitlines() if w.startswith("RESULT")][-1]
    return line.split()[1:]


def test_a_run_from_the_cache_loads_neither_scipy_linalg_nor_numbas_implementations(tmp_path):
    args = ["run", "-o", str(tmp_path / "r.nc"), "--quiet", "--set",
            "particles.n_particles=100", "--set", "time.t_end=0.005"]
    code, linalg, _ = _probe(args)  # fills numba's cache if it is cold
    assert code == "0" and linalg == "False"
    (tmp_path / "r.nc").unlink()
    code, linalg, arraymath = _probe(args)
    assert code == "0" and linalg == "False" and arraymath == "False"
    assert (tmp_path / "r.nc").exists()


_KERNELS = '''
import numpy as np
from numba import njit, prange

@njit(cache=True)
def ramp(n):
    out = np.empty(n)          # needs numba's runtime (NRT)
    for i in range(n):
        out[i] = 0.5 * i
    return out

@njit(cache=True, parallel=True)
def total(x):
    s = np.zeros(4)
    for k in prange(4):        # needs the thread pool, restarted from the cache
        for i in range(k, x.size, 4):
            s[k] += x[i]
    return s.sum()
'''

_CALL = """
import sys
sys.path.insert(0, {dir!r})
from sphlab.startup import lean_cache_loads
installed = lean_cache_loads()
import kernels_probe as k
x = k.ramp(1001)
s = k.total(x)
am = sys.modules.get('numba.np.arraymath')
print(installed, k.ramp.stats.cache_hits.get(k.ramp.signatures[0], 0), s,
      'scipy.linalg' in sys.modules, am._HAVE_BLAS if am else '-', am is None)
"""


def _call(tmp_path):
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "cache"), "NUMBA_NUM_THREADS": "2"}
    return subprocess.run([sys.executable, "-c", _CALL.format(dir=str(tmp_path))],
                          capture_output=True, text=True, env=env, check=True).stdout.split()


def test_lean_cache_loads_compile_on_a_miss_and_load_only_the_runtime_on_a_hit(tmp_path):
    (tmp_path / "kernels_probe.py").write_text(textwrap.dedent(_KERNELS))
    expected = str(0.5 * sum(range(1001)))
    miss = _call(tmp_path)
    # a miss compiles with every implementation loaded, SciPy's BLAS hidden
    assert miss == ["True", "0", expected, "False", "False", "False"]
    hit = _call(tmp_path)
    # a hit runs the same machine code without numba's implementation modules
    assert hit == ["True", "1", expected, "False", "-", "True"]


def test_the_library_keeps_numbas_blas():
    """Only the CLI changes numba's start-up: importing the kernels leaves numba as it is."""
    code = ("import numba.np.arraymath as am, sphlab.neighbors\n"
            "print(am._HAVE_BLAS)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    try:
        import scipy.linalg.cython_blas  # noqa: F401
    except ImportError:
        return
    assert out[-1] == "True"


def test_skip_scipy_blas_changes_nothing_once_numba_is_up():
    code = ("import numba.np.arraymath, sys\nfrom sphlab.startup import skip_scipy_blas\n"
            "print(skip_scipy_blas(), 'scipy.linalg.cython_blas' in sys.modules and "
            "sys.modules['scipy.linalg.cython_blas'] is None)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "False"]
