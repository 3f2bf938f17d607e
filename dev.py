#!/usr/bin/env python3
"""Bootstrap and run tode from a fresh clone with nothing but Python 3.11 and pip.

    python3 dev.py demo [options]   # the main job (`tode demo`)
    python3 dev.py test [pytest options]   # lint + the whole test suite
    python3 dev.py tode <command> ...      # any other tode command

Creates ``.venv/`` from the pinned ``requirements.txt`` when it is missing (or when the
pins changed since it was made) and reuses it otherwise, and installs the system libraries
that pinned wheels load (libusb-1.0 for pyrealsense2) with apt-get when they are missing
and this is root on Debian.
"""

from __future__ import annotations

import hashlib
import os
import shutil
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
STAMP = VENV / ".tode-requirements.sha256"
PINNED = [ROOT / "requirements.txt", ROOT / "pyproject.toml"]
#: free disk space below which the pinned environment cannot be installed: .venv takes
#: about 8 GB (7.8 GB measured on Linux x86_64, most of it torch's CUDA build)
VENV_MIN_FREE_BYTES = 7 * 10**9
#: system libraries that pinned wheels need -> the Debian package that brings each
#: (pyrealsense2 loads libusb-1.0)
SYSTEM_LIBRARIES = {"usb-1.0": "libusb-1.0-0"}


def _fingerprint() -> str:
    digest = hashlib.sha256()
    for path in PINNED:
        digest.update(path.read_bytes())
    return digest.hexdigest()


def _run(*cmd: str | Path) -> None:
    subprocess.run([str(c) for c in cmd], check=True, cwd=ROOT)


def ensure_venv() -> None:
    """Create or refresh .venv so that it matches the pinned requirements."""
    python = BIN / "python"
    if python.exists() and STAMP.exists() and STAMP.read_text().strip() == _fingerprint():
        return
    if sys.version_info < (3, 11):  # noqa: UP036 - dev.py runs on whatever python3 is
        sys.exit(f"dev.py: Python >= 3.11 is needed, this is {sys.version.split()[0]}")
    free = shutil.disk_usage(ROOT).free
    if free < VENV_MIN_FREE_BYTES and not python.exists():
        sys.exit(f"dev.py: {free / 1e9:.1f} GB free on the disk of {ROOT}; the pinned "
                 f"environment (.venv) takes about 8 GB: free some space and run again")
    print(f"dev.py: setting up {VENV} from requirements.txt (first run only) ...", flush=True)
    if not python.exists():
        venv.create(VENV, with_pip=True)
    # no wheel cache: the torch build alone is several GB, and a cached copy beside the
    # installed one has filled a CI machine's disk
    pip = [python, "-m", "pip", "install", "--disable-pip-version-check", "--no-cache-dir", "-q"]
    _run(*pip, "-r", ROOT / "requirements.txt")
    _run(*pip, "--no-deps", "--no-build-isolation", "-e", ROOT)
    STAMP.write_text(_fingerprint() + "\n")


def ensure_system_libraries() -> None:
    """Install the system libraries that pinned wheels load (Debian names), when missing,
    with apt-get if this is root on Debian; otherwise say what is missing (the tests that
    need it then skip)."""
    import ctypes.util

    missing = [package for library, package in SYSTEM_LIBRARIES.items()
               if ctypes.util.find_library(library) is None]
    if not missing:
        return
    if os.name == "posix" and os.geteuid() == 0 and shutil.which("apt-get"):
        print(f"dev.py: installing {' '.join(missing)} with apt-get ...", flush=True)
        env = {**os.environ, "DEBIAN_FRONTEND": "noninteractive"}
        quiet = {"stdout": subprocess.DEVNULL, "env": env}
        if subprocess.run(["apt-get", "update", "-q"], check=False, **quiet).returncode == 0 \
                and subprocess.run(["apt-get", "install", "-y", "-q", *missing], check=False,
                                   **quiet).returncode == 0:
            return
    print(f"dev.py: the system lacks {' '.join(missing)} (Debian packages); pyrealsense2 "
          "cannot load without it, so the tests that need it skip", flush=True)


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    ensure_venv()
    ensure_system_libraries()
    what, rest = argv[0], argv[1:]
    if what == "test":
        lint = subprocess.run([str(BIN / "ruff"), "check", "."], cwd=ROOT)
        if lint.returncode:
            return lint.returncode
        return subprocess.run([str(BIN / "python"), "-m", "pytest", *rest], cwd=ROOT).returncode
    if what == "tode":
        return subprocess.run([str(BIN / "tode"), *rest], cwd=ROOT).returncode
    return subprocess.run([str(BIN / "tode"), what, *rest], cwd=ROOT).returncode


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
