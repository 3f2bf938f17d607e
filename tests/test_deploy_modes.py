"""The modes of `tode complete`: the default is the fastest accuracy-preserving mode that
benchmarks/speed.py measured, --help shows every measured cost, unset flags resolve to
the default, and a checkpoint's export for the ONNX engines is made once and cached."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch

from tode.cli import main as tode_main
from tode.deploy import DepthCompleter
from tode.deploy import completer as completer_module
from tode.deploy.cli_complete import resolve_mode
from tode.deploy.modes import (
    DEFAULT_CUDA_MODE,
    DEFAULT_MODE,
    fastest_preserving,
    is_accuracy_preserving,
    measured_modes,
    modes_help,
)
from tode.models import build_model, save_checkpoint

NET_SIZE = (64, 48)


def test_the_default_is_the_fastest_accuracy_preserving_measured_mode() -> None:
    measured = measured_modes()
    assert measured, "src/tode/deploy/modes.json is missing: run benchmarks/speed.py"
    assert fastest_preserving(measured) == DEFAULT_MODE.name
    record = measured["modes"][DEFAULT_MODE.name]
    assert is_accuracy_preserving(record["rmse_change_pct"], record["delta_105_change_pt"])


def test_accuracy_preserving_means_rmse_within_1pct_and_delta_within_half_a_point() -> None:
    assert is_accuracy_preserving(1.0, -0.5) and is_accuracy_preserving(-0.2, 0.0)
    assert not is_accuracy_preserving(1.01, 0.0)
    assert not is_accuracy_preserving(0.0, -0.51)


def test_fastest_preserving_skips_modes_that_lose_accuracy() -> None:
    modes = {"a-f32": {"accuracy_preserving": True, "own_size_latency_ms": 50.0},
             "b-bf16": {"accuracy_preserving": True, "own_size_latency_ms": 20.0},
             "b-f16": {"accuracy_preserving": False, "own_size_latency_ms": 10.0}}
    assert fastest_preserving({"modes": modes}) == "b-bf16"
    assert fastest_preserving({"modes": {}}) is None


def test_help_lists_every_measured_mode_with_its_cost(capsys: pytest.CaptureFixture[str]
                                                      ) -> None:
    assert tode_main(["complete", "--help"]) == 0
    shown = capsys.readouterr().out
    for name, record in measured_modes()["modes"].items():
        line = next(x for x in shown.splitlines() if x.strip().startswith(name + " "))
        assert f"{record['rmse_change_pct']:+.2f}%" in line
        assert ("accuracy-preserving" if record["accuracy_preserving"]
                else "LOSES ACCURACY") in line
    assert f"{DEFAULT_MODE.name}" in modes_help() and "(default)" in shown


def test_unset_flags_resolve_to_the_default_mode() -> None:
    assert resolve_mode(None, None, "cpu") == (DEFAULT_MODE.engine, DEFAULT_MODE.precision)
    assert resolve_mode(None, None, "cuda:0") == (DEFAULT_CUDA_MODE.engine,
                                                  DEFAULT_CUDA_MODE.precision)
    assert resolve_mode("onnxruntime", None, "cpu") == ("onnxruntime", "f32")
    assert resolve_mode(DEFAULT_MODE.engine, None, "cpu") == (DEFAULT_MODE.engine, "f32")
    assert resolve_mode(None, "f32", "cpu") == (DEFAULT_MODE.engine, "f32")
    assert resolve_mode("torch", "bf16", "cpu") == ("torch", "bf16")


def test_an_export_is_made_once_and_reused(tmp_path: Path,
                                           monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("TODE_CACHE_DIR", str(tmp_path / "cache"))
    torch.manual_seed(0)
    checkpoint = tmp_path / "net.safetensors"
    save_checkpoint(build_model("tode"), checkpoint)
    first = DepthCompleter.from_checkpoint(checkpoint, engine="onnxruntime", size=NET_SIZE)
    exports = list((tmp_path / "cache" / "onnx").glob("*.onnx"))
    assert len(exports) == 1 and f"{NET_SIZE[0]}x{NET_SIZE[1]}" in exports[0].name

    import tode.deploy.export as export_module

    def no_export(*args: object, **kwargs: object) -> None:
        raise AssertionError("exported again")

    monkeypatch.setattr(export_module, "export_onnx", no_export)
    again = DepthCompleter.from_checkpoint(checkpoint, engine="onnxruntime", size=NET_SIZE)
    rgb = torch.rand(1, 3, NET_SIZE[1], NET_SIZE[0]).numpy()
    depth = (torch.rand(1, 1, NET_SIZE[1], NET_SIZE[0]) + 0.5).numpy()
    assert (first.runner(rgb, depth) == again.runner(rgb, depth)).all()


def test_an_unwritable_cache_exports_for_the_run_only(tmp_path: Path,
                                                      monkeypatch: pytest.MonkeyPatch) -> None:
    blocker = tmp_path / "a-file"
    blocker.write_text("not a folder")
    monkeypatch.setattr(completer_module, "cache_dir", lambda: blocker)
    checkpoint = tmp_path / "net.safetensors"
    save_checkpoint(build_model("tode"), checkpoint)
    completer = DepthCompleter.from_checkpoint(checkpoint, engine="onnxruntime", size=NET_SIZE)
    out = completer.runner(torch.rand(1, 3, NET_SIZE[1], NET_SIZE[0]).numpy(),
                           (torch.rand(1, 1, NET_SIZE[1], NET_SIZE[0]) + 0.5).numpy())
    assert out.shape == (1, 1, NET_SIZE[1], NET_SIZE[0])
    assert blocker.read_text() == "not a folder"
