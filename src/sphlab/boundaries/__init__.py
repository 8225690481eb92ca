"""Boundary conditions, one module each: reflective box walls (seed Eq. 7-8), the
circular domain, obstacles, open sides (outflow, buffers) and sources. Import the module
you need (this package imports nothing itself, so declaring a source loads no numba)."""
