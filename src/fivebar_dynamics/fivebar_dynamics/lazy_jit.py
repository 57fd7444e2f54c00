"""numba compilation at a kernel's first call instead of at its module's import.

numba's import costs 0.4 s of CPU. Modules that every `fivebar` command imports (through its
options' defaults) hold kernels that only identification calls; compiled at import, each command
and node would pay that import. Without numba, the kernel runs as plain Python.
"""
from __future__ import annotations

import functools


def jit_on_first_call(fn):
    """fn, compiled by numba.njit(cache=True) when it is first called."""
    compiled = []

    @functools.wraps(fn)
    def call(*args):
        if not compiled:
            try:
                from numba import njit
                compiled.append(njit(cache=True)(fn))
            except ImportError:  # pragma: no cover - numba is in the requirements
                compiled.append(fn)
        return compiled[0](*args)
    return call
