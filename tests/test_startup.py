"""Start-up of `sphlab run`: what it loads (not how long it takes: the machine is shared)."""

import subprocess
import sys

_PROBE = """
import sys
from sphlab.cli import main
code = main(sys.argv[1:])
import numba.np.arraymath as am
print("RESULT", code, "scipy.linalg" in sys.modules, am._HAVE_BLAS, file=sys.stderr)
"""


def _probe(args):
    proc = subprocess.run([sys.executable, "-c", _PROBE, *args], capture_output=True,
                          text=True, check=True)
    line = [w for w in proc.stderr.splitlines() if w.startswith("RESULT")][-1]
    return line.split()[1:]


def test_run_starts_without_scipy_linalg(tmp_path):
    code, linalg, blas = _probe(["run", "-o", str(tmp_path / "r.nc"), "--quiet", "--set",
                                    "particles.n_particles=100", "--set", "time.t_end=0.005"])
    assert code == "0" and linalg == "False" and blas == "False"
    assert (tmp_path / "r.nc").exists()


def test_the_library_keeps_numbas_blas():
    """Only the CLI hides SciPy's BLAS: importing the kernels leaves numba as it is."""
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
