"""The headless browser of test_live's page test: Debian's chromium (apt) and playwright-core
(npm, into the venv), each installed where missing. scripts/test.sh runs this module beside the
first phase, so that the install is not on the realtime lane's path; a lock makes a concurrent
caller wait for it."""
import fcntl
import os
import shutil
import subprocess
import sys

PLAYWRIGHT = "playwright-core@1.66.1"
PREFIX = os.path.join(sys.prefix, "npm")        # npm's prefix: node_modules and the lock


def ensure():
    """(chromium, playwright-core dir), or (None, why) where they cannot be had."""
    os.makedirs(PREFIX, exist_ok=True)
    with open(os.path.join(PREFIX, ".install.lock"), "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        return _install()


def _install():
    chromium = shutil.which("chromium")
    if chromium is None and shutil.which("apt-get") and os.geteuid() == 0:
        for cmd in (["apt-get", "install", "-y", "--no-install-recommends", "chromium"],
                    ["apt-get", "update"],
                    ["apt-get", "install", "-y", "--no-install-recommends", "chromium"]):
            r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
            if cmd[1] == "install" and r.returncode == 0:
                break
        chromium = shutil.which("chromium")
    if chromium is None:
        return None, "no chromium, and apt-get could not install it here"
    npm = shutil.which("npm")
    mod = os.path.join(PREFIX, "node_modules", "playwright-core")
    if not os.path.isdir(mod) and npm:
        subprocess.run([npm, "install", "--prefix", PREFIX, "--no-audit", "--no-fund",
                        PLAYWRIGHT], capture_output=True, text=True, timeout=600)
    if not (os.path.isdir(mod) and shutil.which("node")):
        return None, f"no node, or npm could not install {PLAYWRIGHT} here"
    return chromium, mod


if __name__ == "__main__":
    found = ensure()
    print(f"browser: {found[1] if found[0] is None else ' and '.join(found)}")
