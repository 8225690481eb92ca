"""Start-up of a process that runs sphlab kernels: cached kernels loaded without numba's
full target refresh, and numba without SciPy's BLAS.

Before numba's CPU target loads a compiled function from its on-disk cache it
"refreshes" the target context (``numba.core.caching.Cache.load_overload``): it starts
the runtime (NRT) and imports every implementation module it has (array methods, linear
algebra, random, typed containers, ...) so that new code could be compiled. A cache hit
needs much less: the runtime, which cached code links to; the symbols of numba's hashing
(registered when ``numba.cpython.hashing`` is imported), for code that hashes; numba's
helper and math symbols, registered when the target context is created; and parallel
kernels restart their thread pool from their own reload hooks. Numba extensions of other
packages (entry points) are not loaded on a hit: sphlab's kernels use none. One of those
modules, ``numba.np.arraymath``, also checks at import whether
``scipy.linalg.cython_blas`` can be imported, which loads all of ``scipy.linalg``.

:func:`lean_cache_loads` makes a cache hit start only the runtime and import the hashing
module; a miss (a kernel not
yet compiled on this machine) refreshes as numba does, with SciPy's BLAS hidden
(:func:`skip_scipy_blas`; sphlab's kernels use no BLAS: no ``np.dot`` or ``np.linalg``
in jitted code). The machine code run is the same either way, so results are
bit-identical. Only the ``sphlab run`` command and the workflow's DAG-time check of the
study call them; the library (``import sphlab``) leaves numba as it is.
"""

from __future__ import annotations

import sys

_BLAS = "scipy.linalg.cython_blas"


def skip_scipy_blas() -> bool:
    """Import numba's array implementations with SciPy's BLAS hidden (see the module
    docstring): jitted code that needs BLAS would not compile in this process afterwards.
    Returns whether it did (False: scipy.linalg or numba's arraymath were already
    imported, nothing changed)."""
    if "scipy.linalg" in sys.modules or "numba.np.arraymath" in sys.modules:
        return False
    sys.modules[_BLAS] = None  # `import scipy.linalg.cython_blas` -> ImportError
    try:
        import numba.np.arraymath  # noqa: F401  (its BLAS check now fails fast)
    finally:
        if sys.modules.get(_BLAS, 0) is None:
            del sys.modules[_BLAS]
    return True


def lean_cache_loads() -> bool:
    """For the rest of this process, a kernel found in numba's cache is loaded after
    starting only numba's runtime (and importing its hashing module); a kernel not in the cache refreshes the target context
    (with SciPy's BLAS hidden) and is compiled as usual. Returns whether it was installed
    (False: this numba's cache class does not have the methods it relies on, and
    :func:`skip_scipy_blas` alone was applied)."""
    from numba.core import caching
    from numba.core.runtime import nrt

    cache = caching.Cache
    if getattr(cache.load_overload, "_sphlab_lean", False):
        return True
    needed = ("_load_overload", "_guard_against_spurious_io_errors")
    if not all(hasattr(cache, name) for name in needed) or not hasattr(nrt, "rtsys"):
        skip_scipy_blas()
        return False

    def load_overload(self, sig, target_context):
        nrt.rtsys.initialize(target_context)  # the runtime every cached kernel links to
        import numba.cpython.hashing  # noqa: F401  (registers the hash-secret symbols)
        with self._guard_against_spurious_io_errors():
            cres = self._load_overload(sig, target_context)
        if cres is None:  # a miss: numba compiles next, with every implementation loaded
            skip_scipy_blas()
            target_context.refresh()
        return cres

    load_overload._sphlab_lean = True
    cache.load_overload = load_overload
    return True
