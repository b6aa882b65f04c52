"""The decorator of the optics kernels: the core's (cached, nogil, no fastmath), but with
numpy's error model, so a division by zero gives inf/NaN (caught by a status) instead of
raising inside a sweep; compiled for plain argument types (:func:`delens._core.linking.plain`)."""

from __future__ import annotations

from delens._core.linking import plain

jit = plain(cache=True, fastmath=False, nogil=True, error_model="numpy", no_cfunc_wrapper=True)
