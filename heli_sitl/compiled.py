"""The one JIT configuration of the project's compiled kernels (model, effects, SITL, autopilot).

``kernel`` compiles with numba, caches the machine code beside the source (start-up stays fast
after the first run) and uses numpy's floating-point error model (no Python division checks; a
division by zero gives inf or nan, as in numpy). ``parallel_kernel`` is the same with numba's
parallel loops.
"""

from __future__ import annotations

from numba import njit

kernel = njit(cache=True, error_model="numpy")
parallel_kernel = njit(cache=True, error_model="numpy", parallel=True)
