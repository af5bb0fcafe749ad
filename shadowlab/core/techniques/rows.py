"""How the technique kernels are compiled: a kernel over a range of rows calling a per-row
function, and per-pixel helpers typed once and inlined by LLVM.

A kernel is written as ::

    @row_function
    def _something_row(..., row, out): ...          # the per-pixel work of one row

    @njit(cache=True, nogil=True, _nrt=False)
    def _something_kernel(..., out, row_lo, row_hi):
        for row in range(row_lo, row_hi):
            _something_row(..., row, out)

and run over all rows by ``run_items(_something_kernel, height, ...)``
(:mod:`shadowlab.core.parallel`: Python threads, Numba's thread count, a few ranges per
thread taken in turn, so rows of unequal cost, such as a PCSS penumbra, balance).

Why (measured on the vsm and pcss kernels; the numbers are in the commits that introduced this):

* No ``parallel=True``: Numba types a prange body twice (type inference, then again in the
  parfor lowering) and runs the parfor passes over it, 0.6-1.5 s of compile per kernel even
  for a body that is one call. Its static schedule also gave each thread one contiguous half
  of the image: a PCSS render whose penumbrae lie in one half gained nothing from a second thread.
* :data:`row_function` compiles without Numba's reference counting (``_nrt=False``): every
  array read out of a record (``surf.position``, ``light.view_from_world``) in a per-pixel
  helper would otherwise cost an incref / decref call pair per pixel (the vsm kernel ran
  1.5-1.7x slower). So a row function must not allocate (no ``np.empty``): its scratch comes
  from the caller.
* Row functions and helpers have no Python entry point (``no_cpython_wrapper``): only
  kernels call them, and unboxing records costs compile time. They use NumPy's error model
  (no ZeroDivisionError checks), as Numba compiled the prange body they came from; so the
  code they replace behaves, and runs, as before.
* :data:`device_function` is for per-pixel helpers that several kernels call (the engine
  lookup's receiver, bias and taps, shared with engine_pcss): compiled once per signature and
  cached, then inlined by LLVM (``forceinline``) where called, without reference counting.
  ``inline="always"`` inlines the IR instead, which Numba re-types at every call site of
  every kernel; but in the tightest loops the LLVM-inlined helper measured 3-5 % slower than
  the IR-inlined one (it is optimised on its own before it is inlined), so the receiver and
  the per-pixel kernels' bilinear fetch (vsm/esm/moments/second_depth) stay ``inline="always"``.
  The one-face kernels' fetch (``filterable.one_face_bilinear``) is a device function: it
  measured as fast as inlined, and the first vsm's kernel compiled in 3.7 s instead of 5.6 s.
* A jitted call with an int or bool literal argument (``f(x, 0)``, ``f(x, False)``) compiles
  a specialisation for that literal: pass an ``np.int64`` / ``np.bool_`` constant or a variable.
"""
from __future__ import annotations

from numba import njit

_NO_WRAPPERS = dict(cache=True, _nrt=False, no_cpython_wrapper=True, no_cfunc_wrapper=True)

#: Decorator of a per-row function (cached, no reference counting: it must not allocate; no
#: Python entry point; NumPy's error model, as the prange body it came from had).
row_function = njit(error_model="numpy", **_NO_WRAPPERS)

#: Decorator of a per-pixel helper: typed once per signature and cached, inlined by LLVM.
device_function = njit(error_model="numpy", forceinline=True, **_NO_WRAPPERS)

#: Decorator of a helper on a rare path (e.g. a lookup across cube faces): called, not inlined.
cold_function = njit(**_NO_WRAPPERS)

