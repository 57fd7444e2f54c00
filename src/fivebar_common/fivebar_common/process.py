"""Child processes that must not outlive their parent."""
from __future__ import annotations

import signal

PR_SET_PDEATHSIG = 1


def die_with_parent(sig: int = signal.SIGTERM) -> None:
    """In a child (e.g. as Popen's preexec_fn): receive `sig` when the parent dies, even by
    SIGKILL (Linux), so that nothing is left running on its own. Elsewhere: nothing."""
    try:
        import ctypes
        ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, int(sig))
    except (OSError, AttributeError):
        pass
