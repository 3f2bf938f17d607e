"""dev.py, the bootstrap of a fresh clone: a disk too full for the environment is said in
one line before pip starts."""

import importlib.util
import shutil
from collections import namedtuple
from pathlib import Path

import pytest

DEV_PY = Path(__file__).resolve().parents[1] / "dev.py"
Usage = namedtuple("Usage", "total used free")


def _dev(monkeypatch: pytest.MonkeyPatch, root: Path):
    spec = importlib.util.spec_from_file_location("dev_bootstrap", DEV_PY)
    dev = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(dev)
    monkeypatch.setattr(dev, "ROOT", root)
    monkeypatch.setattr(dev, "VENV", root / ".venv")
    monkeypatch.setattr(dev, "BIN", root / ".venv" / "bin")
    monkeypatch.setattr(dev, "STAMP", root / ".venv" / "stamp")
    return dev


def test_a_full_disk_stops_the_setup_with_one_line_before_pip(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    dev = _dev(monkeypatch, tmp_path)
    monkeypatch.setattr(shutil, "disk_usage", lambda _path: Usage(10**12, 10**12, 3 * 10**8))
    ran: list = []
    monkeypatch.setattr(dev, "_run", lambda *cmd: ran.append(cmd))
    monkeypatch.setattr(dev.venv, "create", lambda *a, **k: ran.append(a))
    with pytest.raises(SystemExit) as stop:
        dev.ensure_venv()
    message = str(stop.value)
    assert message.startswith("dev.py: 0.3 GB free on the disk of ") and "\n" not in message
    assert "about 8 GB" in message
    assert ran == [] and not (tmp_path / ".venv").exists()


def test_enough_space_goes_on_to_create_the_environment(
        monkeypatch: pytest.MonkeyPatch, tmp_path: Path) -> None:
    dev = _dev(monkeypatch, tmp_path)
    monkeypatch.setattr(shutil, "disk_usage", lambda _path: Usage(10**12, 0, 9 * 10**9))
    monkeypatch.setattr(dev, "_fingerprint", lambda: "pins")
    created: list = []
    monkeypatch.setattr(dev.venv, "create", lambda path, **_k: created.append(path)
                        or (path / "bin").mkdir(parents=True))
    commands: list = []
    monkeypatch.setattr(dev, "_run", lambda *cmd: commands.append(cmd))
    dev.ensure_venv()
    assert created == [tmp_path / ".venv"]
    assert [c[-1] for c in commands] == [tmp_path / "requirements.txt", tmp_path]
    assert (tmp_path / ".venv" / "stamp").read_text() == "pins\n"
