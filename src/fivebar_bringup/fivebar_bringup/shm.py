"""Fast DDS shared-memory files of our own runs: noted while a run lives, removed when no process
holds them any more (a run or a node ended by SIGKILL cannot remove its own).

Fast DDS keeps, per participant, a segment /dev/shm/fastrtps_<id> with a lock file <segment>_el
that its owner holds locked (flock) while it lives: a segment whose lock nobody holds is a
leftover. Only participant segments that processes of our runs had open are ever removed; Linux
only.
"""
from __future__ import annotations

import fcntl
import json
import os
import tempfile

SHM = "/dev/shm"


def state_dir() -> str:
    return os.path.join(tempfile.gettempdir(), f"fivebar-shm-{os.getuid()}")


def segments_of(pid: int) -> set:
    """The Fast DDS segments process pid has open or mapped (empty if it is gone)."""
    found = set()
    try:
        for name in os.listdir(f"/proc/{pid}/fd"):
            try:
                target = os.readlink(f"/proc/{pid}/fd/{name}")
            except OSError:
                continue
            if target.startswith(SHM + "/fastrtps_"):
                found.add(target[:-3] if target.endswith("_el") else target)
        with open(f"/proc/{pid}/maps") as f:
            maps = f.read()
        mark = " " + SHM + "/fastrtps_"         # a mapped file's path ends its line
        i = maps.find(mark)
        while i >= 0:
            end = maps.find("\n", i)
            found.add(maps[i + 1:end if end >= 0 else None].rstrip())
            i = maps.find(mark, i + 1)
    except OSError:
        pass
    return found


def in_use(segment: str) -> bool:
    """A live process holds the segment's lock (or the lock cannot be tested)."""
    try:
        fd = os.open(segment + "_el", os.O_RDONLY)
    except FileNotFoundError:
        return False
    except OSError:
        return True
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        fcntl.flock(fd, fcntl.LOCK_UN)
        return False
    except OSError:
        return True
    finally:
        os.close(fd)


def remove_unused(segments) -> list:
    """Remove each participant segment (with its lock file) that no process holds; the removed.
    Port segments (fastrtps_port<N>) are shared by every participant of a domain and are left to
    Fast DDS, which takes over stale ones itself."""
    removed = []
    for seg in sorted(segments):
        name = os.path.basename(seg)
        if not name.startswith("fastrtps_") or name.startswith("fastrtps_port") or in_use(seg):
            continue
        for path in (seg, seg + "_el"):
            try:
                os.unlink(path)
                removed.append(path)
            except FileNotFoundError:
                pass
            except OSError:
                continue
    return removed


class RunSegments:
    """The segments of one run (its own process and its children), noted in a state file so that
    the next run can remove them if this one is killed."""

    def __init__(self):
        os.makedirs(state_dir(), exist_ok=True)
        self.path = os.path.join(state_dir(), f"{os.getpid()}.json")
        self.segments = set()

    def note(self, pids):
        new = set()
        for pid in pids:
            new |= segments_of(pid)
        if not new <= self.segments:
            self.segments |= new
            tmp = self.path + ".tmp"
            with open(tmp, "w") as f:
                json.dump(sorted(self.segments), f)
            os.replace(tmp, self.path)

    def finish(self) -> list:
        """At the end of the run (the children gone): remove what they left, forget the run."""
        removed = remove_unused(self.segments)
        try:
            os.unlink(self.path)
        except OSError:
            pass
        return removed


def clean_stale() -> list:
    """Remove the leftovers of our earlier runs whose process is gone; the removed files."""
    removed = []
    try:
        names = os.listdir(state_dir())
    except OSError:
        return removed
    for name in names:
        if not name.endswith(".json"):
            continue
        pid = int(name[:-5]) if name[:-5].isdigit() else -1
        if pid > 0 and os.path.exists(f"/proc/{pid}"):
            continue
        path = os.path.join(state_dir(), name)
        try:
            with open(path) as f:
                segments = json.load(f)
        except (OSError, ValueError):
            segments = []
        removed += remove_unused(s for s in segments
                                 if isinstance(s, str) and s.startswith(SHM + "/fastrtps_"))
        try:
            os.unlink(path)
        except OSError:
            pass
    return removed
