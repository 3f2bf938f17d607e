"""One entry per extension point (docs/architecture.md, "Where to add things"): an engine,
a network, a dataset kind or a command added by its one registration is picked up
everywhere that lists, checks or runs them, and every command module is built the same
way."""

from __future__ import annotations

import argparse
import importlib
import inspect
import sys
import types
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import torch
from torch import nn

from tode import cli_args
from tode.cli import COMMANDS
from tode.cli import main as tode_main
from tode.cli_args import parse_dataset_spec
from tode.data import kinds
from tode.data.transcg import TransCG
from tode.deploy import DepthCompleter
from tode.deploy.cpu import CpuInfo
from tode.deploy.modes import Mode, choose_mode, default_mode, fallback_order, mode_names
from tode.deploy.policies import DEFAULT_MASK_HEAD_POLICY, DEFAULT_POLICY
from tode.deploy.runners import (
    ENGINE_REGISTRY,
    Engine,
    RunOptions,
    TorchRunner,
    check_engine,
    checkpoint_header,
)
from tode.engine.config import config_from_dict
from tode.errors import InputError
from tode.models import build_model, list_models, registry, save_checkpoint
from tode.models.heads import DEPTH_AND_MASK, DEPTH_ONLY, has_mask_head, heads_for

ROOT = Path(__file__).resolve().parents[1]
FAKE_NETWORK = "fake-net"
FAKE_ENGINE = "fake-engine"
#: a precision no real engine has, so that only the fake entry can bring it
FAKE_PRECISION = "q4"
FAKE_KIND = "fake-kind"
FAKE_COMMAND = "fake-command"
FAKE_COMMAND_MODULE = "tode_test_fake_command"
FAKE_COMMAND_EXIT = 7
#: ranked before every real engine's fallback
FAKE_FALLBACK_RANK = -1
NET_SIZE = (64, 48)
SHARED_FLAGS = (cli_args.SIZE_FLAG, cli_args.LIMIT_FLAG, cli_args.NO_PROGRESS_FLAG,
                cli_args.DATASET_FLAG, cli_args.DATASET_OPTION_FLAG)
#: a CPU of a family no row below was measured on (the fallback decides its default)
UNMEASURED_CPU = CpuInfo("AMD EPYC 7B12", ("avx2",), ("FP32", "INT8", "BIN", "EXPORT_IMPORT"))
MEASURED_CPU = CpuInfo("Some other CPU", ("avx2", "avx512f"), ("FP32", "INT8"))


class FakeNet(nn.Module):
    """A network outside the built-in ones, with the transparency head as an option."""

    def __init__(self, mask_head: bool = False) -> None:
        super().__init__()
        self.heads = heads_for(mask_head)
        self.conv = nn.Conv2d(4, len(self.heads), 1)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor) -> torch.Tensor:
        out = self.conv(torch.cat([rgb, depth], dim=1))
        return torch.cat([depth + out[:, :1], out[:, 1:]], dim=1)


def build_fake_net(**kwargs: Any) -> FakeNet:
    """The fake network's builder, the timm way (options passed on)."""
    return FakeNet(**kwargs)


@pytest.fixture
def fake_network(monkeypatch: pytest.MonkeyPatch) -> str:
    """:data:`FAKE_NETWORK` registered by ``register_model`` (gone after the test)."""
    monkeypatch.setattr(registry, "_REGISTRY", dict(registry._registered()))
    registry.register_model(FAKE_NETWORK)(build_fake_net)
    return FAKE_NETWORK


def _frame(rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    width, height = NET_SIZE
    rgb = rng.integers(0, 255, (height, width, 3), dtype=np.uint8)
    depth = rng.uniform(0.5, 2.0, (height, width)).astype(np.float32)
    return rgb, depth


# -- network -------------------------------------------------------------------------


@pytest.mark.parametrize("mask_head", [True, False])
def test_a_registered_network_declares_its_heads_once(fake_network: str, tmp_path: Path,
                                                      mask_head: bool) -> None:
    assert fake_network in list_models()
    model = build_model(fake_network, mask_head=mask_head)
    assert model.heads == (DEPTH_AND_MASK if mask_head else DEPTH_ONLY)
    # the network, its config, a checkpoint's header, its runner and its completer agree
    path = tmp_path / "fake.safetensors"
    save_checkpoint(model, path)
    header = checkpoint_header(path)
    assert header is not None
    runner = TorchRunner(model)
    assert (has_mask_head(model) == has_mask_head(model.model_config) == has_mask_head(header[0])
            == runner.mask_head == mask_head)
    completer = DepthCompleter.from_checkpoint(path, mode="torch-f32")
    assert completer.mask_head == mask_head
    assert completer.policy == (DEFAULT_MASK_HEAD_POLICY if mask_head else DEFAULT_POLICY)
    rgb, depth = _frame(np.random.default_rng(0))
    assert (completer.complete(rgb, depth, depth_scale=1.0).mask is not None) == mask_head


def test_the_built_in_networks_declare_their_heads() -> None:
    assert build_model("dfnet").heads == DEPTH_ONLY
    assert build_model("tode", mask_head=True).heads == DEPTH_AND_MASK
    assert not has_mask_head(build_model("tode")) and not has_mask_head({"name": "tode"})
    assert has_mask_head(types.SimpleNamespace(mask_head=True))  # a runner
    assert not has_mask_head(object())


# -- engine --------------------------------------------------------------------------


@pytest.fixture
def fake_engine(monkeypatch: pytest.MonkeyPatch) -> Engine:
    """:data:`FAKE_ENGINE` at f32 and :data:`FAKE_PRECISION`, in the registry for the test
    only, first in the fallback; it runs the checkpoint in torch (as f32)."""
    def build(path: Path, options: RunOptions, model: Any) -> TorchRunner:
        return TorchRunner(model, options.device)

    entry = Engine(FAKE_ENGINE, ("f32", FAKE_PRECISION), "a fake engine of the tests", build,
                   runs_onnx=False, fallback_rank=FAKE_FALLBACK_RANK)
    monkeypatch.setitem(ENGINE_REGISTRY, FAKE_ENGINE, entry)
    return entry


def _flat(text: str) -> str:
    return " ".join(text.split())


def test_a_registered_engine_shows_in_tode_complete_help(
        fake_engine: Engine, capsys: pytest.CaptureFixture[str]) -> None:
    assert tode_main(["complete", "--help"]) == 0
    shown = _flat(capsys.readouterr().out)
    assert f"{FAKE_ENGINE} f32|{FAKE_PRECISION}: a fake engine of the tests" in shown
    # the choices of --engine and --precision
    assert f"openvino,{FAKE_ENGINE}}}" in shown and f"int8,{FAKE_PRECISION}}}" in shown


def test_a_registered_engine_is_among_the_modes(fake_engine: Engine, fake_network: str,
                                                tmp_path: Path) -> None:
    name = Mode(FAKE_ENGINE, FAKE_PRECISION).name
    assert name in mode_names()
    assert choose_mode(name, None, None, "cpu").mode == Mode(FAKE_ENGINE, FAKE_PRECISION)
    assert check_engine(FAKE_ENGINE, FAKE_PRECISION) is fake_engine
    with pytest.raises(InputError, match=f"one of .*{FAKE_ENGINE}"):
        check_engine("nope")
    # the fallback ranks it first; a CPU without measured latencies falls back to it
    assert fallback_order()[0] == Mode(FAKE_ENGINE, "f32")
    row = {"mode": f"{FAKE_ENGINE}-f32", "cpu": MEASURED_CPU.to_dict(), "precision_ran": "f32",
           "own_size_latency_ms": 1.0, "rmse_change_pct": 0.0, "delta_105_change_pt": 0.0,
           "accuracy_preserving": True}
    assert default_mode(UNMEASURED_CPU, [row]).mode == Mode(FAKE_ENGINE, "f32")
    # and the API builds its runner through the entry
    path = tmp_path / "fake.safetensors"
    save_checkpoint(build_model(fake_network), path)
    completer = DepthCompleter.from_checkpoint(path, engine=FAKE_ENGINE)
    assert completer.mode == f"{FAKE_ENGINE}-f32" and isinstance(completer.runner, TorchRunner)


def test_a_registered_engine_is_measured_by_benchmarks_speed(
        fake_engine: Engine, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.syspath_prepend(str(ROOT / "benchmarks"))
    speed = importlib.import_module("speed")
    measured = speed.registered_modes("cpu")
    assert Mode(FAKE_ENGINE, FAKE_PRECISION) in measured
    assert Mode(FAKE_ENGINE, "f32") in speed.registered_modes("cuda")  # runs the checkpoint


# -- reader --------------------------------------------------------------------------


class FakeReader(TransCG):
    """A reader outside the built-in ones, with an option of its own."""

    def __init__(self, root: str | Path, split: str | None = None, *,
                 fake_option: int = 0, **options: Any) -> None:
        super().__init__(root, split, **options)
        self.fake_option = fake_option


@pytest.fixture
def fake_kind(monkeypatch: pytest.MonkeyPatch) -> str:
    """:data:`FAKE_KIND` registered by ``register_kind`` (gone after the test)."""
    monkeypatch.setattr(kinds, "_REGISTRY", dict(kinds._REGISTRY))
    kinds.register_kind(FAKE_KIND, FakeReader, splits=lambda root: ["test"])
    return FAKE_KIND


def test_a_registered_dataset_kind_is_read_and_checked_everywhere(
        fake_kind: str, capsys: pytest.CaptureFixture[str]) -> None:
    assert parse_dataset_spec(f"{fake_kind}:/data/fake:test") == (fake_kind,
                                                                    Path("/data/fake"), "test")
    assert "fake_option" in kinds.kind_options(fake_kind)
    assert tode_main(["data", "check", "--help"]) == 0
    assert fake_kind in _flat(capsys.readouterr().out)
    with pytest.raises(InputError, match=f"choose from .*{fake_kind}"):
        parse_dataset_spec("nope:/data/fake")
    data = {"train": [{"kind": fake_kind, "root": "fake", "split": "test"}],
            "val": [{"kind": fake_kind, "root": "fake", "split": "test"}]}
    assert config_from_dict({"data": data}).data.train[0].kind == fake_kind
    with pytest.raises(InputError, match=rf"data\.train\[0\]\.kind.*{fake_kind}"):
        config_from_dict({"data": {**data, "train": [{**data["train"][0], "kind": "nope"}]}})


# -- command -------------------------------------------------------------------------


def _shared_flag_actions() -> dict[str, argparse.Action]:
    """Each shared flag as :mod:`tode.cli_args` builds it."""
    parser = argparse.ArgumentParser()
    cli_args.add_size_argument(parser, "size")
    cli_args.add_limit_argument(parser, "limit")
    cli_args.add_no_progress_argument(parser)
    cli_args.add_dataset_argument(parser, "dataset")
    cli_args.add_dataset_option_argument(parser)
    return {a.option_strings[0]: a for a in parser._actions if a.option_strings}


@pytest.mark.parametrize("name", sorted(COMMANDS))
def test_every_command_module_is_built_the_same_way(name: str) -> None:
    module = importlib.import_module(COMMANDS[name][0])
    parser = module.build_parser()
    assert isinstance(parser, argparse.ArgumentParser)
    assert parser.prog.split()[:2] == ["tode", name]
    assert list(inspect.signature(module.main).parameters) == ["argv"]
    assert inspect.signature(module.main).return_annotation in (int, "int")
    # the shared flags it has are cli_args' own (form, type and destination)
    shared = _shared_flag_actions()
    for action in parser._actions:
        flag = next((s for s in action.option_strings if s in SHARED_FLAGS), None)
        if flag is not None:
            same = shared[flag]
            assert (type(action), action.dest, action.metavar, action.type, action.nargs) == (
                type(same), same.dest, same.metavar, same.type, same.nargs), (name, flag)


def test_a_command_added_to_commands_is_dispatched_and_listed(
        monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    module = types.ModuleType(FAKE_COMMAND_MODULE)

    def build_parser() -> argparse.ArgumentParser:
        return argparse.ArgumentParser(prog=f"tode {FAKE_COMMAND}")

    def main(argv: list[str]) -> int:
        build_parser().parse_args(argv)
        return FAKE_COMMAND_EXIT

    module.build_parser, module.main = build_parser, main  # type: ignore[attr-defined]
    monkeypatch.setitem(sys.modules, FAKE_COMMAND_MODULE, module)
    monkeypatch.setitem(COMMANDS, FAKE_COMMAND, (FAKE_COMMAND_MODULE, "a fake command"))
    assert tode_main(["--help"]) == 0
    assert f"{FAKE_COMMAND}  a fake command" in capsys.readouterr().out
    assert tode_main([FAKE_COMMAND]) == FAKE_COMMAND_EXIT
