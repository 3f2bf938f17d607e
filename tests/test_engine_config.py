"""The training config: schema errors name the key, overrides, dataset roots, shipped configs."""

from __future__ import annotations

import re
from pathlib import Path

import pytest
import yaml

from tode.data.preprocess import Preprocessing
from tode.engine.config import (
    apply_overrides,
    config_from_dict,
    config_to_dict,
    env_var,
    load_config,
    parse_root_args,
    resolve_roots,
)
from tode.errors import InputError

CONFIGS = Path(__file__).resolve().parents[1] / "configs"
MINIMAL = {"data": {"train": [{"kind": "transcg", "root": "transcg", "split": "train"}],
                    "val": [{"kind": "transcg", "root": "transcg", "split": "test"}]}}


def _write(tmp_path: Path, data: dict) -> Path:
    path = tmp_path / "cfg.yaml"
    path.write_text(yaml.safe_dump(data))
    return path


def test_defaults_are_the_papers_setting() -> None:
    config = config_from_dict(MINIMAL)
    assert (config.optim.lr, config.optim.weight_decay) == (1e-3, 0.05)
    assert (config.schedule.milestones, config.schedule.gamma) == ([20, 30, 35], 0.1)
    assert (config.trainer.epochs, config.data.batch_size) == (40, 16)
    assert config.data.preprocessing == Preprocessing()  # the package's one default
    assert config.data.augment is True


@pytest.mark.parametrize(("data", "key"), [
    ({"optim": {"lrr": 1.0}}, "optim.lrr"),
    ({"trainer": {"epoch": 3}}, "trainer.epoch"),
    ({"bogus": 1}, "bogus"),
    ({"data": {"train": [{"kind": "transcg", "root": "x", "splt": "a"}]}}, "data.train[0].splt"),
])
def test_unknown_key_is_named(data: dict, key: str) -> None:
    with pytest.raises(InputError, match=f"unknown config key {re.escape(repr(key))}"):
        config_from_dict(data)


@pytest.mark.parametrize(("data", "key"), [
    ({"optim": {"lr": "fast"}}, "optim.lr"),
    ({"trainer": {"epochs": 2.5}}, "trainer.epochs"),
    ({"trainer": {"epochs": True}}, "trainer.epochs"),
    ({"data": {"size": [320, "x"]}}, r"data.size\[1\]"),
    ({"deterministic": "yes"}, "deterministic"),
    ({"trainer": {"precision": "64"}}, "trainer.precision"),
    ({"data": {"train": [{"kind": "transcg", "root": "/abs/path"}]}}, r"data.train\[0\].root"),
    ({"data": {"aspect_squash": 1.5}}, "data.aspect_squash"),
    ({"data": {"zoom": -0.1}}, "data.zoom"),
    ({"data": {"depth_dropout": 1.2}}, "data.depth_dropout"),
    ({"data": {"colour_shift": -2}}, "data.colour_shift"),
    ({"data": {"colour_shift": 1.5}}, "data.colour_shift"),
])
def test_wrong_type_or_value_is_named(data: dict, key: str) -> None:
    with pytest.raises(InputError, match=rf"config key '{key}'"):
        config_from_dict(data)


def test_yaml_scientific_notation_without_dot_is_a_float() -> None:
    assert config_from_dict({"optim": {"lr": "1e-4"}}).optim.lr == pytest.approx(1e-4)


def test_overrides_parse_yaml_values_and_create_mappings(tmp_path: Path) -> None:
    path = _write(tmp_path, MINIMAL)
    config = load_config(path, ["optim.lr=2e-4", "schedule.milestones=[1, 2]",
                                "model.name=dfnet", "model.options.bn_eps=0.001",
                                "trainer.devices=2"])
    assert config.optim.lr == pytest.approx(2e-4)
    assert config.schedule.milestones == [1, 2]
    assert config.model.name == "dfnet" and config.model.options == {"bn_eps": 0.001}
    assert config.trainer.devices == 2
    with pytest.raises(InputError, match=r"'optim\.lrr'"):
        load_config(path, ["optim.lrr=1"])
    with pytest.raises(InputError, match="KEY=VALUE"):
        apply_overrides({}, ["optim.lr"])


def test_data_holds_one_preprocessing_and_round_trips(tmp_path: Path) -> None:
    data = {**MINIMAL["data"], "size": [160, 120], "depth_range": [0.3, 1.5],
            "rgb_resize": "bilinear"}
    config = load_config(_write(tmp_path, {"data": data}), ["data.size=[96, 72]"])
    assert config.data.preprocessing == Preprocessing(size=(96, 72), depth_range=(0.3, 1.5),
                                                      rgb_resize="bilinear")
    plain = config_to_dict(config)
    # written as the YAML keys it was read from, plain lists (safe_dump refuses tuples)
    assert {k: plain["data"][k] for k in ("size", "depth_range", "rgb_resize")} == {
        "size": [96, 72], "depth_range": [0.3, 1.5], "rgb_resize": "bilinear"}
    assert "preprocessing" not in plain["data"]
    again = tmp_path / "again.yaml"
    again.write_text(yaml.safe_dump(plain, sort_keys=False))
    assert load_config(again) == config
    # one key alone changes one field; the others keep the package default
    only = config_from_dict({"data": {**MINIMAL["data"], "depth_range": [0.5, 2.0]}})
    assert only.data.preprocessing == Preprocessing(depth_range=(0.5, 2.0))
    with pytest.raises(InputError, match=r"config key 'data\.depth_range': depth_range must "
                                         r"be \(lo, hi\) metres with 0 <= lo < hi"):
        config_from_dict({"data": {"depth_range": [1.5, 0.3]}})
    with pytest.raises(InputError, match=r"config key 'data\.size': size must be"):
        config_from_dict({"data": {"size": [320, 0]}})
    with pytest.raises(InputError, match=r"unknown config key 'data\.preprocessing' \(known "
                                         r"here: train, val, size, depth_range, rgb_resize, "):
        config_from_dict({"data": {"preprocessing": {"size": [320, 240]}}})


def test_bad_file_is_named(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="not found"):
        load_config(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("a: [1, 2\n")
    with pytest.raises(InputError, match=r"bad.yaml: not valid YAML"):
        load_config(bad)


def test_roots_from_cli_then_environment(tmp_path: Path) -> None:
    config = config_from_dict(MINIMAL)
    full = tmp_path / "full"
    full.mkdir()
    (full / "metadata.json").write_text("{}")
    assert env_var("transcg") == "TODE_TRANSCG_ROOT"
    assert resolve_roots(config, {}, {"TODE_TRANSCG_ROOT": str(full)}) == {"transcg": full}
    assert resolve_roots(config, parse_root_args([f"transcg={full}"]), {}) == {"transcg": full}
    with pytest.raises(InputError, match=r"transcg \(--root transcg=PATH or TODE_TRANSCG_ROOT\)"):
        resolve_roots(config, {}, {})
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(InputError, match=rf"{empty}: dataset root 'transcg' is empty"):
        resolve_roots(config, {"transcg": str(empty)}, {})
    with pytest.raises(InputError, match="is not a folder"):
        resolve_roots(config, {"transcg": str(tmp_path / "missing")}, {})
    with pytest.raises(InputError, match="not a root this config uses"):
        resolve_roots(config, {"transcg": str(full), "other": str(full)}, {})


@pytest.mark.parametrize("name", sorted(p.stem for p in CONFIGS.glob("*.yaml")))
def test_shipped_configs_load(name: str) -> None:
    config = load_config(CONFIGS / f"{name}.yaml")
    assert config.data.train and config.data.val
    assert all("/" not in ds.root for ds in (*config.data.train, *config.data.val))


@pytest.mark.parametrize("name", ["transcg", "cleargrasp_ood_to_cleargrasp",
                                  "cleargrasp_ood_to_transcg"])
def test_paper_configs_are_the_papers_setting(name: str) -> None:
    config = load_config(CONFIGS / f"{name}.yaml")
    assert (config.optim.lr, config.optim.weight_decay) == (1e-3, 0.05)
    assert (config.schedule.milestones, config.schedule.gamma) == ([20, 30, 35], 0.1)
    assert (config.trainer.epochs, config.data.batch_size) == (40, 16)
    assert config.data.preprocessing.size == (320, 240) and config.data.augment
    assert config.model.name == "tode"


#: MINIMAL with the objects' masks, which a trained or scored transparency head needs
OBJECTS = {"data": {group: [{**ds, "options": {"mask_policy": "objects"}}]
                    for group, (ds,) in MINIMAL["data"].items()}}


def test_mask_weight_needs_the_transparency_head() -> None:
    assert config_from_dict(MINIMAL).loss.mask_weight == 0.0
    head = {"model": {"options": {"mask_head": True}}}
    assert config_from_dict({**MINIMAL, **head}).loss.mask_weight == 0.0  # allowed
    config = config_from_dict({**OBJECTS, **head, "loss": {"mask_weight": 0.5}})
    assert config.loss.mask_weight == 0.5
    with pytest.raises(InputError, match=r"config key 'loss\.mask_weight'.*mask_head: true"):
        config_from_dict({**MINIMAL, "loss": {"mask_weight": 0.5}})
    with pytest.raises(InputError, match=r"config key 'loss\.mask_weight': must be >= 0"):
        config_from_dict({**MINIMAL, **head, "loss": {"mask_weight": -0.1}})
    # TransCG's reference rule (an isolated scene's mask is the whole frame) is refused as
    # the head's target, in training and validation alike
    for group in ("train", "val"):
        reference = {"data": {**OBJECTS["data"], group: MINIMAL["data"][group]}}
        with pytest.raises(InputError, match=rf"config key 'data\.{group}\[0\]\.options\."
                                             r"mask_policy': .*set mask_policy: objects"):
            config_from_dict({**reference, **head, "loss": {"mask_weight": 0.5}})
    with pytest.raises(InputError, match=r"'data\.train\[0\]\.options\.mask_policy'"):
        config_from_dict({**MINIMAL, **head, "trainer": {"monitor": "val/mask_iou"}})
    with pytest.raises(InputError, match=r"config key 'model\.options\.mask_head': expected bool"):
        config_from_dict({**MINIMAL, "model": {"options": {"mask_head": "yes"}}})


def test_every_monitor_has_a_name_in_the_done_line() -> None:
    from tode.engine.cli_train import SCORE_NAMES
    from tode.engine.config import MONITORS

    assert set(SCORE_NAMES) == set(MONITORS)
    assert MONITORS == {"val/rmse": "min", "val/mask_iou": "max", "val/mask_ap": "max"}
