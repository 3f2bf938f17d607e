#!/usr/bin/env python3
"""Bootstrap and run tode from a fresh clone with nothing but Python 3.11 and pip.

    python3 dev.py demo [options]   # the main job (`tode demo`)
    python3 dev.py test [pytest options]   # lint + the whole test suite
    python3 dev.py tode <command> ...      # any other tode command

Creates ``.venv/`` from the pinned ``requirements.txt`` when it is missing (or when the
pins changed since it was made) and reuses it otherwise.
"""

from __future__ import annotations

import hashlib
import os
import subprocess
import sys
import venv
from pathlib import Path

ROOT = Path(__file__).resolve().parent
VENV = ROOT / ".venv"
BIN = VENV / ("Scripts" if os.name == "nt" else "bin")
STAMP = VENV / ".tode-requirements.sha256"
PINNED = [ROOT / "requirements.txt", ROOT / "pyproject.toml"]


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
    print(f"dev.py: setting up {VENV} from requirements.txt (first run only) ...", flush=True)
    if not python.exists():
        venv.create(VENV, with_pip=True)
    # no wheel cache: the torch build alone is several GB, and a cached copy beside the
    # installed one has filled a CI machine's disk
    pip = [python, "-m", "pip", "install", "--disable-pip-version-check", "--no-cache-dir", "-q"]
    _run(*pip, "-r", ROOT / "requirements.txt")
    _run(*pip, "--no-deps", "--no-build-isolation", "-e", ROOT)
    STAMP.write_text(_fingerprint() + "\n")


def main(argv: list[str]) -> int:
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__)
        return 0
    ensure_venv()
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
