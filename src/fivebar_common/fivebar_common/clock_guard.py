"""A receiver's notion of sim time from /clock ticks that no single tick can move for good."""
from __future__ import annotations


class ClockGuard:
    """Follows /clock. A tick that goes forward by at most max_step_ns (or repeats) is taken at
    once. Any other tick (the first one, a jump ahead, or back in time: a restarted clock) is
    only held: the next tick confirms it when it lies within [held, held + max_step_ns], else the
    held tick is dropped and counted as rejected. A single foreign or corrupt tick is thus never
    taken, not even as the first one; a real start, restart or jump is taken one tick late."""

    def __init__(self, max_step_ns: int):
        if max_step_ns <= 0:
            raise ValueError("max_step_ns must be > 0")
        self.max_step_ns = int(max_step_ns)
        self.now: int | None = None
        self.held: int | None = None
        self.rejected = 0
        self.restarts = 0
        self.held_why = ""              # how the held tick differed from the time taken
        self.dropped_why = ""           # the same, of the last tick dropped

    def offer(self, t_ns: int) -> bool:
        """True when t_ns is taken as the new time (then `now` is t_ns)."""
        t_ns = int(t_ns)
        if self.now is not None and 0 <= t_ns - self.now <= self.max_step_ns:
            self._drop_held()
            self.now = t_ns
            return True
        if self.held is not None and 0 <= t_ns - self.held <= self.max_step_ns:
            if self.now is not None and t_ns < self.now:
                self.restarts += 1
            self.now, self.held = t_ns, None
            return True
        self._drop_held()
        self.held = t_ns
        if self.now is None:
            self.held_why = "as the first tick"
        else:
            d = (t_ns - self.now) * 1e-9
            self.held_why = (f"{-d:.6g} s back in time" if d < 0 else
                             f"{d:.6g} s ahead, more than the {self.max_step_ns * 1e-9:g} s "
                             f"allowed")
        return False

    def _drop_held(self):
        if self.held is not None:
            self.rejected += 1
            self.dropped_why = self.held_why
            self.held = None
