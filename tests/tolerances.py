"""The tolerances of the tests that compare numbers (CONVENTIONS.md, "Numbers across machines").

Bit for bit (``np.array_equal``) is kept for what must be identical on one machine: a rerun
of the same code path on the same input. Everything else is compared with one of these:

- two code paths that compute the same quantity (a fused kernel against the general one, a
  direct solver call against a wrapper's packing): they may round differently, and which BLAS
  kernel or SIMD loop rounds how depends on the CPU;
- a stored reference (``tests/data/*.npz``, written on one machine): a closed loop carries a
  rounding difference forward, and 200 steps of S2 amplify it to a few 1e-12 (measured
  3.5e-12 m under ``OPENBLAS_CORETYPE=Prescott`` against the AVX-512 kernel).
"""

#: Two code paths for the same array: relative and absolute slack of a few thousand ulps at
#: the sizes of the QP's data (entries up to about 1e3), far below anything with meaning.
CROSS_PATH_RTOL = 1e-12
CROSS_PATH_ATOL = 1e-12

#: A trajectory (states in m and rad, controls in m/s and rad/s, h in m) against a stored
#: reference from another machine: 1 nm, a thousand times the largest rounding spread measured.
REFERENCE_ATOL = 1e-9
