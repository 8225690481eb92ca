"""Start-up of a process that runs sphlab kernels: numba without SciPy's BLAS.

When numba's CPU target first loads a compiled function (even from its on-disk cache)
it imports every implementation module it has; one of them, ``numba.np.arraymath``,
checks at import whether ``scipy.linalg.cython_blas`` can be imported, which loads all
of ``scipy.linalg`` (measured: a third of numba's own start-up on this 2-core VM).
sphlab's kernels use no BLAS (no ``np.dot``, ``np.linalg`` in jitted code), so
:func:`skip_scipy_blas` makes that one check fail fast, for the rest of the process:
jitted code that needs BLAS (numba's ``np.dot`` on arrays, ``np.linalg``) would not
compile in it. Only the ``sphlab run`` command calls it, and only when nothing has
imported ``scipy.linalg`` yet; the library (``import sphlab``) never does.
"""

from __future__ import annotations

import sys

_BLAS = "scipy.linalg.cython_blas"


def skip_scipy_blas() -> bool:
    """Import numba's array implementations with SciPy's BLAS hidden (see the module
    docstring). Returns whether it did (False: scipy.linalg or numba's arraymath were
    already imported, nothing changed)."""
    if "scipy.linalg" in sys.modules or "numba.np.arraymath" in sys.modules:
        return False
    sys.modules[_BLAS] = None  # `import scipy.linalg.cython_blas` -> ImportError
    try:
        import numba.np.arraymath  # noqa: F401  (its BLAS check now fails fast)
    finally:
        if sys.modules.get(_BLAS, 0) is None:
            del sys.modules[_BLAS]
    return True
