"""The shared command-line parsers and exit codes (tode.cli_args), and the name lists
that configs and command lines check without importing torch."""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

import pytest

from tode.cli_args import (
    DATASET_OPTION_FLAG,
    parse_dataset_options,
    parse_dataset_spec,
    parse_key_value,
    parse_on_error,
    parse_size,
)
from tode.data.kinds import ON_ERROR_CHOICES, kind_names
from tode.engine.config import TRAINER_PRECISIONS, config_from_dict
from tode.errors import InputError
from tode.names import DEPTH_LOSSES
from tode.protocols import PROTOCOLS

#: modules that name what configs and command lines accept: none may import torch
TORCH_FREE = ("tode.cli", "tode.cli_args", "tode.cli_docs", "tode.engine.config",
              "tode.engine.cli_eval", "tode.engine.cli_train", "tode.engine.cli_demo",
              "tode.data", "tode.data.cli_data",
              "tode.models", "tode.models.cli_convert", "tode.synth", "tode.synth.cli_synth")


def test_parse_size_reads_width_by_height_and_names_the_flag() -> None:
    assert parse_size("320x240") == (320, 240)
    assert parse_size("64X48") == (64, 48)
    for bad in ("320", "320x", "x240", "0x240", "-3x4", "320by240"):
        with pytest.raises(InputError, match=r"^--out-size '.*': expected WIDTHxHEIGHT"):
            parse_size(bad, "--out-size")


def test_dataset_spec_roots_may_hold_colons(tmp_path: Path) -> None:
    assert parse_dataset_spec("transcg:/data/t:") == ("transcg", Path("/data/t"), None)
    assert parse_dataset_spec("folder:/a:b/c") == ("folder", Path("/a:b/c"), None)
    with_colon = tmp_path / "caps:1"
    with_colon.mkdir()
    assert parse_dataset_spec(f"folder:{with_colon}") == ("folder", with_colon, None)
    assert parse_dataset_spec(f"transcg:{with_colon}:test") == ("transcg", with_colon, "test")


@pytest.mark.parametrize(("text", "needle"), [
    ("transcg", "expected KIND:ROOT"), (":/data", "expected KIND:ROOT"),
    ("transcg:", "expected KIND:ROOT"), ("kitti:/data", "unknown dataset kind 'kitti'")])
def test_bad_dataset_spec_is_named(text: str, needle: str) -> None:
    with pytest.raises(InputError, match=rf"^--dataset {text!r}: {needle}"):
        parse_dataset_spec(text)


def test_key_value_parses_yaml_unless_told_not_to() -> None:
    flag = DATASET_OPTION_FLAG
    assert parse_key_value("depth_range=[0.3, 1.5]", flag) == ("depth_range", [0.3, 1.5])
    assert parse_key_value("epochs=3", "--set") == ("epochs", 3)
    assert parse_key_value("camera=", flag) == ("camera", None)
    assert parse_key_value("t=/data/yes", "--root", yaml_value=False) == ("t", "/data/yes")
    with pytest.raises(InputError, match=rf"^{flag} 'camera': expected KEY=VALUE, e\.g\. a=1$"):
        parse_key_value("camera", flag, example="a=1")
    with pytest.raises(InputError, match=rf"^{flag} 'a=\[1': the value is not valid YAML"):
        parse_key_value("a=[1", flag)


def test_on_error_speaks_the_datasets_vocabulary_and_reads_the_old_fail(
        capsys: pytest.CaptureFixture) -> None:
    assert ON_ERROR_CHOICES == ("raise", "skip")
    assert [parse_on_error(v) for v in ON_ERROR_CHOICES] == list(ON_ERROR_CHOICES)
    assert capsys.readouterr().err == ""
    assert parse_on_error("fail") == "raise"
    assert capsys.readouterr().err == "note: --on-error fail is deprecated; use --on-error raise\n"
    with pytest.raises(argparse.ArgumentTypeError, match=r"^'ignore': choose from raise, skip$"):
        parse_on_error("ignore")


@pytest.mark.parametrize("command", ["tode.engine.cli_eval", "tode.data.cli_data"])
def test_every_dataset_command_reads_one_dataset_option_flag(
        command: str, capsys: pytest.CaptureFixture) -> None:
    import importlib

    parser = importlib.import_module(command).build_parser()
    fixed = (["--fill", "raw", "--dataset", "transcg:x", "--protocol", "transcg"]
             if command.endswith("cli_eval") else ["check", "--dataset", "transcg:x"])
    args = parser.parse_args([*fixed, "--dataset-option", "camera=d435", "--dataset-option",
                              "a=1"])
    assert args.dataset_option == ["camera=d435", "a=1"]
    # the older spellings, one warning each
    args = parser.parse_args([*fixed, "-o", "camera=d435", "--option", "b=[2]"])
    assert args.dataset_option == ["camera=d435", "b=[2]"]
    assert capsys.readouterr().err.count(f"deprecated and will be removed; use "
                                         f"{DATASET_OPTION_FLAG}") == 2
    assert parse_dataset_options(args.dataset_option) == {"camera": "d435", "b": [2]}
    with pytest.raises(InputError, match=rf"^{DATASET_OPTION_FLAG} 'camera': expected KEY"):
        parse_dataset_options(["camera"])


MINIMAL = {"kind": "transcg", "root": "transcg"}


@pytest.mark.parametrize(("data", "key", "known"), [
    ({"data": {"train": [{**MINIMAL, "kind": "kitti"}]}}, r"data\.train\[0\]\.kind",
     kind_names()),
    ({"eval": {"protocol": "nyu"}}, r"eval\.protocol", tuple(PROTOCOLS)),
    ({"loss": {"depth_loss": "huber"}}, r"loss\.depth_loss", DEPTH_LOSSES),
    ({"data": {"rgb_resize": "lanczos"}}, r"data\.rgb_resize", ("bilinear", "area")),
    ({"data": {"on_error": "ignore"}}, r"data\.on_error", ("raise", "skip")),
    ({"trainer": {"precision": "bf16"}}, r"trainer\.precision", TRAINER_PRECISIONS),
])
def test_config_refuses_an_unknown_name(data: dict, key: str, known: tuple[str, ...]) -> None:
    with pytest.raises(InputError, match=rf"config key '{key}': .* is not one of "
                                         rf"{', '.join(known)}$"):
        config_from_dict(data)


def test_every_command_lives_in_a_cli_module_beside_its_library() -> None:
    from tode.cli import COMMANDS

    src = Path(__file__).resolve().parents[1] / "src"
    for name, (module, _) in COMMANDS.items():
        package, _, leaf = module.rpartition(".")
        assert leaf.startswith("cli_") and package.count(".") == 1, (name, module)
    # and every cli_*.py of a package is a command's (or a part of tode complete's, or the
    # quantizer's: python -m tode.deploy.quantize)
    leaves = {module for module, _ in COMMANDS.values()} | {"tode.robots.cli_bag",
                                                             "tode.deploy.cli_quantize"}
    found = {".".join(p.relative_to(src).with_suffix("").parts)
             for p in src.glob("tode/*/cli_*.py")}
    assert found == leaves


def test_configs_and_command_lines_do_not_import_torch() -> None:
    code = (f"import importlib, sys\nfor m in {TORCH_FREE!r}:\n    importlib.import_module(m)\n"
            "assert 'torch' not in sys.modules, [m for m in sys.modules if 'torch' in m][:3]")
    subprocess.run([sys.executable, "-c", code], check=True)


def test_python_dash_m_tode_runs_the_tode_command() -> None:
    import tode

    done = subprocess.run([sys.executable, "-m", "tode", "--version"], capture_output=True,
                          text=True, check=True)
    assert done.stdout.strip() == f"tode {tode.__version__}"
