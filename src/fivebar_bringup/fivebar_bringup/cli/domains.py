"""The ROS_DOMAIN_ID of a run: its processes' environment, and a domain that no participant
on this host uses."""
from __future__ import annotations

import os
import sys

from .common import UsageError


# the variables that name a Fast DDS XML profile file (Fast DDS 2, 3)
PROFILE_VARS = ("FASTRTPS_DEFAULT_PROFILES_FILE", "FASTDDS_DEFAULT_PROFILES_FILE")
DISCOVERY_PROFILE = "fastdds_discovery.xml"


def missing_profile(env) -> tuple | None:
    """(variable, path of config/fastdds_discovery.xml) to set when env names no Fast DDS
    profile of its own, else None (a profile of the user's wins)."""
    if any(env.get(v) for v in PROFILE_VARS):
        return None
    from .run_options import config_dir
    return PROFILE_VARS[0], os.path.join(config_dir(), DISCOVERY_PROFILE)


def with_discovery_profile(env):
    """env with config/fastdds_discovery.xml as its Fast DDS profile, unless it names one."""
    missing = missing_profile(env)
    if missing:
        env[missing[0]] = missing[1]
    return env


# OpenBLAS starts a thread pool when numpy loads, and its threads spin before they sleep: about
# 0.1 s of CPU per process (numpy's import 0.24 -> 0.13 core-s), for BLAS calls that no node makes
# large enough to share; a recorded case D run takes 5.80 -> 5.23 core-s in all, the same states
SERIAL_BLAS = ("OPENBLAS_NUM_THREADS", "1")
# what the suite's processes get unless the environment sets it (fivebar run; the tests)
NODE_ENV = {
    "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    "RCUTILS_COLORIZED_OUTPUT": "0",
    # publish in the caller's thread: lower and steadier loop latency than the asynchronous default
    "RMW_FASTRTPS_PUBLICATION_MODE": "SYNCHRONOUS",
    SERIAL_BLAS[0]: SERIAL_BLAS[1],
}


def ros_env(domain_id):
    env = with_discovery_profile(dict(os.environ))
    env["ROS_DOMAIN_ID"] = str(domain_id)
    prefix = sys.prefix
    paths = env.get("AMENT_PREFIX_PATH", "")
    if prefix not in paths.split(os.pathsep):
        env["AMENT_PREFIX_PATH"] = prefix + (os.pathsep + paths if paths else "")
    for k, v in NODE_ENV.items():
        env.setdefault(k, v)
    return env


DOMAINS = range(100, 233)


def domain_in_use(domain: int) -> bool:
    """A DDS participant of this host is in the domain: a UDP port of the domain's range
    (7400 + 250 d .. + 249, the RTPS port mapping) is bound (/proc/net/udp, udp6)."""
    lo, hi = 7400 + 250 * domain, 7400 + 250 * domain + 249
    for name in ("/proc/net/udp", "/proc/net/udp6"):
        try:
            with open(name) as f:
                next(f)
                for line in f:
                    port = int(line.split()[1].rsplit(":", 1)[1], 16)
                    if lo <= port <= hi:
                        return True
        except (OSError, StopIteration, ValueError, IndexError):
            continue
    return False


def nobody_to_discover(env, domain: int) -> bool:
    """No participant the run could discover is in the domain: discovery stays on this host
    (ROS_AUTOMATIC_DISCOVERY_RANGE LOCALHOST or OFF, no ROS_STATIC_PEERS) and no participant of
    this host is in it. Checked before the run's own participant exists."""
    local = env.get("ROS_AUTOMATIC_DISCOVERY_RANGE", "").upper() in ("LOCALHOST", "OFF")
    return local and not env.get("ROS_STATIC_PEERS", "").strip() and not domain_in_use(domain)


def default_domain():
    """A domain in 100..232 that no participant on this host uses (first free one from a
    pid-dependent start); UsageError when all are taken."""
    start = os.getpid() % len(DOMAINS)
    for i in range(len(DOMAINS)):
        d = DOMAINS[(start + i) % len(DOMAINS)]
        if not domain_in_use(d):
            return d
    raise UsageError("no free ROS_DOMAIN_ID in 100..232 on this host: give one with --domain-id")
