"""The wheel, built from this checkout and opened: it must hold every module, the bundled
models, ``modes.json`` and the ``tode`` console script, so that ``pip install`` gives a
working ``tode`` with its models (package data a wrong pattern would silently drop).

Built offline with the environment's own setuptools (``pip wheel --no-deps
--no-build-isolation --no-index``) from a copy of the sources, so the checkout gets no
``build/`` or ``*.egg-info``.
"""

from __future__ import annotations

import shutil
import subprocess
import sys
import tomllib
import zipfile
from pathlib import Path

import pytest

from tode.pretrained import BUNDLED

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / "src"
#: what the build reads besides src/ (pyproject's readme)
BUILD_FILES = ("pyproject.toml", "README.md")
BUILD_TIMEOUT_S = 300


@pytest.fixture(scope="module")
def wheel(tmp_path_factory: pytest.TempPathFactory) -> zipfile.ZipFile:
    tree = tmp_path_factory.mktemp("tree")
    for name in BUILD_FILES:
        shutil.copy(ROOT / name, tree / name)
    shutil.copytree(SRC, tree / "src",
                    ignore=shutil.ignore_patterns("__pycache__", "*.pyc", "*.egg-info"))
    out = tmp_path_factory.mktemp("wheel")
    run = subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps",
                          "--no-build-isolation", "--no-index", "--wheel-dir", str(out),
                          str(tree)], capture_output=True, text=True, timeout=BUILD_TIMEOUT_S)
    assert run.returncode == 0, run.stdout + run.stderr
    (path,) = out.glob("tode-*.whl")
    return zipfile.ZipFile(path)


def test_the_wheel_holds_every_module(wheel: zipfile.ZipFile) -> None:
    modules = {p.relative_to(SRC).as_posix() for p in SRC.rglob("*.py")
               if "__pycache__" not in p.parts}
    assert {"tode/cli.py", "tode/deploy/completer.py"} <= modules
    assert modules <= set(wheel.namelist())


def test_the_wheel_holds_the_bundled_models_and_modes_json(wheel: zipfile.ZipFile) -> None:
    from tode.deploy.quantize import calibration_path

    # every bundled model ships its int8 calibration, where tode looks for it
    calibrations = [calibration_path(Path("tode/pretrained") / file).as_posix()
                    for file, _ in BUNDLED.values()]
    data = [f"tode/pretrained/{file}" for file, _ in BUNDLED.values()] + calibrations + [
        "tode/deploy/modes.json", "tode/colormaps.npz"]
    for name in data:
        assert wheel.read(name) == (SRC / name).read_bytes(), name


def test_the_wheel_installs_the_tode_command_and_the_pinned_dependencies(
        wheel: zipfile.ZipFile) -> None:
    info = next(n.split("/")[0] for n in wheel.namelist() if n.endswith(".dist-info/METADATA"))
    entry_points = wheel.read(f"{info}/entry_points.txt").decode()
    assert "[console_scripts]" in entry_points and "tode = tode.cli:main" in entry_points
    metadata = wheel.read(f"{info}/METADATA").decode()
    required = {line.split(":", 1)[1].strip() for line in metadata.splitlines()
                if line.startswith("Requires-Dist:") and "extra ==" not in line}
    pinned = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]["dependencies"]
    assert required == set(pinned)
