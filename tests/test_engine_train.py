"""Training on Lightning: a few steps on a fixture, checkpoints that load, the NaN guard,
resume after kill -9 at the same global step, and clear errors before training starts."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from test_engine_fixtures import SIZE, write_transcg

from tode.engine.config import config_from_dict, load_config
from tode.engine.train import TrainingError, train
from tode.errors import InputError
from tode.losses import TodeLoss
from tode.models import load_checkpoint

KILL_TIMEOUT_S = 240
POLL_S = 0.5


def tiny_config(run_dir: Path, **trainer: object) -> dict:
    """2 training scenes x 4 frames at 64x48, batch 4: 2 steps per epoch."""
    source = {"kind": "transcg", "root": "fixture", "options": {"camera": "d435"}}
    return {
        "run_dir": str(run_dir), "seed": 0,
        "model": {"name": "tode", "options": {}},
        "data": {"train": [{**source, "split": "train"}], "val": [{**source, "split": "test"}],
                 "size": list(SIZE), "depth_range": [0.3, 1.5], "batch_size": 4, "workers": 0,
                 "augment": True},
        "schedule": {"milestones": [1], "gamma": 0.1},
        "trainer": {"epochs": 2, "accelerator": "cpu", "devices": 1, "log_every_n_steps": 1,
                    **trainer},
    }


@pytest.fixture(scope="module")
def fixture_root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_transcg(tmp_path_factory.mktemp("engine") / "fixture")


def _ckpt(path: Path) -> dict:
    return torch.load(path, map_location="cpu", weights_only=True)


def test_two_epochs_write_loadable_checkpoints_and_logs(tmp_path: Path,
                                                        fixture_root: Path) -> None:
    config = config_from_dict(tiny_config(tmp_path / "run"))
    result = train(config, {"fixture": fixture_root}, progress=False)
    assert (result.global_step, result.epoch) == (4, 2)
    last = _ckpt(result.last_checkpoint)  # weights_only=True must succeed
    assert last["global_step"] == 4
    assert last["hyper_parameters"]["model"] == {"name": "tode"}
    recorded = {"size": [64, 48], "depth_range": [0.3, 1.5], "rgb_resize": "area"}
    assert last["hyper_parameters"]["preprocessing"] == recorded
    # MultiStepLR actually stepped once per epoch: milestone 1 -> lr 1e-4 after epoch 1
    scheduler = last["lr_schedulers"][0]
    assert scheduler["last_epoch"] == 2
    assert last["optimizer_states"][0]["param_groups"][0]["lr"] == pytest.approx(1e-4)
    assert result.best_checkpoint is not None and result.best_checkpoint.name == "best.ckpt"
    assert result.best_score is not None and result.best_score > 0
    assert result.monitor == "val/rmse"
    model = load_checkpoint(result.best_checkpoint)
    assert model.checkpoint_info["format"] == "lightning"
    assert model.preprocessing.to_dict() == recorded
    out = model(torch.rand(1, 3, 48, 64), torch.rand(1, 1, 48, 64))
    assert out.shape == (1, 1, 48, 64)
    run = tmp_path / "run"
    metrics = (run / "csv" / "version_0" / "metrics.csv").read_text()
    assert "val/rmse" in metrics and "lr-AdamW" in metrics and "train/loss_step" in metrics
    assert list((run / "tensorboard" / "version_0").glob("events.out.tfevents.*"))
    assert yaml.safe_load((run / "config.yaml").read_text())["data"]["size"] == [64, 48]
    assert not list(run.rglob("*.part*")), "temporary checkpoint files left behind"


def test_nan_loss_stops_with_message_and_keeps_last_good_checkpoint(
        tmp_path: Path, fixture_root: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    calls = {"train": 0}
    original = TodeLoss.forward

    def poisoned(self: TodeLoss, pred, gt, mask, K, logit=None):
        out = original(self, pred, gt, mask, K, logit)
        if pred.requires_grad:
            calls["train"] += 1
            if calls["train"] == 3:  # the first step of epoch 2
                out["loss"] = out["loss"] * float("nan")
        return out

    monkeypatch.setattr(TodeLoss, "forward", poisoned)
    config = config_from_dict(tiny_config(tmp_path / "run", checkpoint_every_n_steps=1))
    with pytest.raises(TrainingError, match=r"training loss is nan .*global step 2.*last "
                                            r"good checkpoint is .*last\.ckpt"):
        train(config, {"fixture": fixture_root}, progress=False)
    last = _ckpt(tmp_path / "run" / "checkpoints" / "last.ckpt")
    assert last["global_step"] == 2
    assert all(torch.isfinite(v).all() for v in last["state_dict"].values()
               if v.is_floating_point())


def test_unwritable_run_folder_and_missing_root_fail_before_training(
        tmp_path: Path, fixture_root: Path) -> None:
    blocker = tmp_path / "file"
    blocker.write_text("not a folder")
    config = config_from_dict(tiny_config(blocker / "run"))
    with pytest.raises(InputError, match="run folder is not writable"):
        train(config, {"fixture": fixture_root}, progress=False)
    empty = tmp_path / "empty"
    empty.mkdir()
    config = config_from_dict(tiny_config(tmp_path / "run"))
    with pytest.raises(InputError, match=f"{empty}: dataset root is empty"):
        train(config, {"fixture": empty}, progress=False)
    assert not (tmp_path / "run" / "checkpoints").exists()


@pytest.mark.slow
def test_kill_9_then_resume_auto_continues_at_the_same_global_step(
        tmp_path: Path, fixture_root: Path) -> None:
    run = tmp_path / "run"
    cfg = tmp_path / "cfg.yaml"
    cfg.write_text(yaml.safe_dump(tiny_config(run, epochs=1000, checkpoint_every_n_steps=1)))
    env = {**os.environ, "TODE_FIXTURE_ROOT": str(fixture_root)}
    proc = subprocess.Popen([sys.executable, "-m", "tode.cli", "train", "--config", str(cfg),
                             "--no-progress"], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.PIPE)
    last = run / "checkpoints" / "last.ckpt"
    deadline = time.monotonic() + KILL_TIMEOUT_S
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if last.is_file() and _ckpt(last)["global_step"] >= 3:
                break
            time.sleep(POLL_S)
        assert proc.poll() is None, proc.stderr.read().decode()[-2000:] if proc.stderr else ""
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == -signal.SIGKILL
    saved = _ckpt(last)  # complete and readable although the process was killed
    step = saved["global_step"]
    assert step >= 3
    config = load_config(cfg, [f"trainer.max_steps={step + 2}"])
    result = train(config, {"fixture": fixture_root}, resume="auto", progress=False)
    assert result.global_step == step + 2
    assert _ckpt(last)["global_step"] == step + 2
    assert result.epoch >= saved["epoch"]


#: optimiser steps of the learning test, and the masked RMSE (m) its frames must end below
LEARN_STEPS = 48
LEARN_RMSE_BOUND = 0.05


def test_training_learns_the_frames_it_sees(tmp_path: Path, fixture_root: Path) -> None:
    """The optimiser step must do something: on the 8 training frames (no augmentation),
    the loss falls and the masked RMSE drops well below the untrained network's."""
    from tode.data import open_dataset
    from tode.engine.evaluate import evaluate, model_method
    from tode.engine.train import build_module

    raw = tiny_config(tmp_path / "learn", max_steps=LEARN_STEPS, epochs=LEARN_STEPS,
                      val_every_n_epochs=LEARN_STEPS)
    raw["data"]["augment"] = False
    raw["schedule"] = {"milestones": [LEARN_STEPS], "gamma": 0.1}
    config = config_from_dict(raw)
    frames = open_dataset("transcg", fixture_root, "train", size=SIZE, camera="d435",
                          depth_range=config.data.preprocessing.depth_range)

    def masked_rmse(model: torch.nn.Module) -> float:
        return evaluate(model_method(model), frames, "transcg", progress=False).summary["rmse"]

    torch.manual_seed(config.seed)
    before = masked_rmse(build_module(config).model)
    result = train(config, {"fixture": fixture_root}, progress=False)
    assert result.global_step == LEARN_STEPS
    after = masked_rmse(load_checkpoint(result.last_checkpoint))
    assert after < LEARN_RMSE_BOUND < before
    csv_text = (tmp_path / "learn" / "csv" / "version_0" / "metrics.csv").read_text()
    rows = [line.split(",") for line in csv_text.strip().splitlines()]
    column = rows[0].index("train/loss_step")
    losses = [float(r[column]) for r in rows[1:] if len(r) > column and r[column]]
    assert len(losses) >= LEARN_STEPS // 2
    assert np.mean(losses[-4:]) < 0.5 * np.mean(losses[:4])


def test_model_init_starts_from_the_given_weights_and_refuses_another_network(
        tmp_path: Path) -> None:
    from tode.engine.train import build_module, init_weights
    from tode.models import build_model, save_checkpoint

    torch.manual_seed(3)
    source = build_model("tode", fusion=False)
    save_checkpoint(source, tmp_path / "source.safetensors")
    raw = tiny_config(tmp_path / "run")
    raw["model"] = {"name": "tode", "options": {"fusion": False},
                    "init": str(tmp_path / "source.safetensors")}
    module = build_module(config_from_dict(raw))
    assert not torch.equal(module.model.state_dict()["final.3.weight"],
                           source.state_dict()["final.3.weight"])
    init_weights(module, raw["model"]["init"])
    for key, value in source.state_dict().items():
        assert torch.equal(module.model.state_dict()[key], value), key
    other = build_module(config_from_dict(tiny_config(tmp_path / "other")))
    with pytest.raises(InputError, match=r"model\.init holds"):
        init_weights(other, raw["model"]["init"])


def _head_config(run_dir: Path) -> dict:
    raw = tiny_config(run_dir, epochs=1)
    raw["model"] = {"name": "tode", "options": {"residual": "filled", "mask_head": True}}
    raw["loss"] = {"mask_weight": 1.0}
    for group in ("train", "val"):  # the head learns the objects' masks (not TransCG's rule)
        for ds in raw["data"][group]:
            ds["options"] = {**ds["options"], "mask_policy": "objects"}
    return raw


def test_training_with_the_mask_head_logs_it_and_saves_a_head_checkpoint(
        tmp_path: Path, fixture_root: Path) -> None:
    from tode.models import save_checkpoint, split_output

    config = config_from_dict(_head_config(tmp_path / "run"))
    result = train(config, {"fixture": fixture_root}, progress=False)
    assert result.global_step == 2
    csv_text = (tmp_path / "run" / "csv" / "version_0" / "metrics.csv").read_text()
    rows = [line.split(",") for line in csv_text.strip().splitlines()]
    header = rows[0]
    assert "train/mask_step" in header and "val/mask_iou" in header and "val/mask_ap" in header

    def column(name: str) -> list[float]:
        i = header.index(name)
        return [float(r[i]) for r in rows[1:] if len(r) > i and r[i]]

    assert len(column("train/mask_step")) == 2
    assert all(np.isfinite(column("train/mask_step") + column("train/loss_step")))
    (iou,), (ap,) = column("val/mask_iou"), column("val/mask_ap")
    assert 0.0 <= iou <= 1.0 and 0.0 <= ap <= 1.0
    model = load_checkpoint(result.last_checkpoint)
    assert model.model_config == {"name": "tode", "residual": "filled", "mask_head": True}
    rgb, depth = torch.rand(1, 3, 48, 64), torch.rand(1, 1, 48, 64)
    with torch.no_grad():
        out = model(rgb, depth)
    assert out.shape == (1, 2, 48, 64) and torch.isfinite(out).all()
    # the safetensors export round-trips the head as well
    save_checkpoint(model, tmp_path / "head.safetensors")
    exported = load_checkpoint(tmp_path / "head.safetensors")
    assert exported.model_config == model.model_config
    with torch.no_grad():
        torch.testing.assert_close(exported(rgb, depth), out)
    assert split_output(out)[1] is not None


def test_model_init_from_a_checkpoint_without_the_head_keeps_its_depth_weights(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    from tode.engine.train import build_module, init_weights
    from tode.models import build_model, save_checkpoint

    torch.manual_seed(4)
    source = build_model("tode", residual="filled")
    save_checkpoint(source, tmp_path / "source.safetensors")
    raw = _head_config(tmp_path / "run")
    raw["model"]["init"] = str(tmp_path / "source.safetensors")
    module = build_module(config_from_dict(raw))
    fresh = {k: v.clone() for k, v in module.model.state_dict().items()}
    init_weights(module, raw["model"]["init"])
    loaded = module.model.state_dict()
    for key, value in source.state_dict().items():
        assert torch.equal(loaded[key], value), key
    head = sorted(k for k in loaded if k.startswith("mask_final."))
    assert head and sorted(set(loaded) - set(source.state_dict())) == head
    for key in head:
        assert torch.equal(loaded[key], fresh[key]), key
    printed = capsys.readouterr().out.strip().splitlines()
    assert len(printed) == 1 and "newly initialised: " in printed[0]
    assert sorted(printed[0].split("newly initialised: ")[1].split(", ")) == head
    # any other difference is still refused
    raw["model"]["options"]["fusion"] = False
    with pytest.raises(InputError, match=r"model\.init holds"):
        init_weights(build_module(config_from_dict(raw)), raw["model"]["init"])


def test_model_init_partial_loads_the_tensors_a_narrower_student_shares(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    """A student with the teacher's encoder and a narrower decoder: the encoder's tensors
    come from the teacher, every tensor whose shape differs keeps its fresh value."""
    from tode.engine.train import build_module, init_weights
    from tode.models import build_model, save_checkpoint

    torch.manual_seed(5)
    teacher = build_model("tode", residual="filled")
    save_checkpoint(teacher, tmp_path / "teacher.safetensors")
    raw = tiny_config(tmp_path / "run")
    raw["model"] = {"name": "tode", "init": str(tmp_path / "teacher.safetensors"),
                    "init_partial": True,
                    "options": {"residual": "filled", "decoder_channels": [128, 48, 32, 24],
                                "head_channels": 24}}
    module = build_module(config_from_dict(raw))
    fresh = {k: v.clone() for k, v in module.model.state_dict().items()}
    init_weights(module, raw["model"]["init"], partial=True)
    loaded, source = module.model.state_dict(), teacher.state_dict()
    same = [k for k in loaded if k in source and source[k].shape == loaded[k].shape]
    assert any(k.startswith("encoder.") for k in same)
    assert all(k in same for k in loaded if k.startswith("encoder."))
    for key in same:
        assert torch.equal(loaded[key], source[key]), key
    changed = [k for k in loaded if k not in same]
    assert "final.0.weight" in changed and "decoder.up4._net.0.weight" in changed
    for key in changed:
        assert torch.equal(loaded[key], fresh[key]), key
    printed = capsys.readouterr().out.strip().splitlines()
    assert printed == [f"starting from {len(same)} of the {len(loaded)} tensors of the network "
                       f"from {tmp_path / 'teacher.safetensors'} (model.init_partial); "
                       f"{len(changed)} newly initialised"]
    # without the flag the narrower network is refused, as before
    with pytest.raises(InputError, match=r"model\.init holds"):
        init_weights(module, raw["model"]["init"])
    # and another kind of network is refused with it
    other = tiny_config(tmp_path / "other")
    other["model"] = {"name": "dfnet"}
    with pytest.raises(InputError, match="'tode' network, but the config trains 'dfnet'"):
        init_weights(build_module(config_from_dict(other)), raw["model"]["init"], partial=True)


def test_model_init_partial_needs_model_init(tmp_path: Path) -> None:
    raw = tiny_config(tmp_path / "run")
    raw["model"] = {"name": "tode", "init_partial": True}
    with pytest.raises(InputError, match=r"model\.init_partial.*without model\.init"):
        config_from_dict(raw)


def test_a_head_trained_with_mask_weight_0_is_frozen(tmp_path: Path) -> None:
    from tode.engine.train import build_module

    raw = _head_config(tmp_path / "run")
    raw["loss"] = {"mask_weight": 0.0}
    model = build_module(config_from_dict(raw)).model
    assert not any(p.requires_grad for p in model.mask_final.parameters())
    assert all(p.requires_grad for n, p in model.named_parameters()
               if not n.startswith("mask_final."))


def test_model_init_from_the_bundled_model_into_a_head(tmp_path: Path) -> None:
    from tode.engine.train import build_module, init_weights
    from tode.pretrained import pretrained_path

    raw = _head_config(tmp_path / "run")
    raw["model"]["init"] = "tode-synth-160"
    module = build_module(config_from_dict(raw))
    init_weights(module, "tode-synth-160")
    bundled = load_checkpoint(pretrained_path("tode-synth-160")).state_dict()
    loaded = module.model.state_dict()
    assert all(torch.equal(loaded[k], v) for k, v in bundled.items())


def test_train_only_the_head_leaves_every_other_weight_and_statistic_as_it_was(
        tmp_path: Path, fixture_root: Path) -> None:
    from tode.models import save_checkpoint

    torch.manual_seed(7)
    source = _random_head_model()
    save_checkpoint(source, tmp_path / "source.safetensors")
    raw = _head_config(tmp_path / "run")
    raw["model"]["init"] = str(tmp_path / "source.safetensors")
    raw["model"]["train_only"] = ["mask_final"]
    raw["trainer"]["monitor"] = "val/mask_iou"
    result = train(config_from_dict(raw), {"fixture": fixture_root}, progress=False)
    assert result.global_step == 2 and result.monitor == "val/mask_iou"
    assert result.best_score is not None and 0.0 <= result.best_score <= 1.0
    trained = load_checkpoint(result.last_checkpoint).state_dict()
    before = source.state_dict()
    head = [k for k in before if k.startswith("mask_final.")]
    for key, value in before.items():
        if key not in head:  # weights and BatchNorm running statistics alike
            assert torch.equal(trained[key], value), key
    moved = [k for k in head if k.endswith("weight") and not torch.equal(trained[k], before[k])]
    assert moved, "the head was not trained"
    assert any(k.endswith("running_mean") and not torch.equal(trained[k], before[k])
               for k in head), "the head's BatchNorm statistics did not move"


def _random_head_model() -> torch.nn.Module:
    """A random network with the head, as a checkpoint to start from."""
    from tode.models import build_model

    return build_model("tode", residual="filled", mask_head=True)


def test_train_only_and_monitor_are_checked_before_training(tmp_path: Path) -> None:
    from tode.engine.train import build_module

    raw = _head_config(tmp_path / "run")
    raw["model"]["train_only"] = ["mask_head_typo"]
    with pytest.raises(InputError, match=r"'model\.train_only': 'mask_head_typo' is not a "
                                         r"submodule of the network \(encoder, "):
        build_module(config_from_dict(raw))
    raw["model"]["train_only"] = []
    with pytest.raises(InputError, match=r"'model\.train_only': is empty: name the"):
        config_from_dict(raw)
    with pytest.raises(InputError, match=r"'trainer\.monitor': 'val/iou' is not one of "):
        config_from_dict(tiny_config(tmp_path / "run", monitor="val/iou"))
    with pytest.raises(InputError, match=r"'trainer\.monitor': 'val/mask_iou' scores a "
                                         r"transparency head"):
        config_from_dict(tiny_config(tmp_path / "run", monitor="val/mask_iou"))


def test_fine_tuning_into_a_head_allows_the_heads_own_options_only() -> None:
    from tode.engine.train import adds_mask_head

    source = {"name": "tode", "residual": "filled"}
    assert adds_mask_head(source, {**source, "mask_head": True})
    assert adds_mask_head(source, {**source, "mask_head": True,
                                   "mask_head_inputs": "features+input"})
    assert not adds_mask_head(source, {**source, "mask_head_inputs": "features+input"})
    assert not adds_mask_head(source, {"name": "tode", "residual": "raw", "mask_head": True})


#: a student's widths: every stage narrower and shallower than the paper's network
STUDENT_WIDTHS = {"embed_dim": 8, "depths": [1, 1, 1, 1], "num_heads": [1, 2, 4, 8],
                  "decoder_channels": [16, 16, 16, 8], "head_channels": 8,
                  "mask_head_channels": 8}


def _teacher(path: Path, size: tuple[int, int] = SIZE) -> torch.nn.Module:
    """A random network with the head, saved at ``path`` with the fixture's preprocessing."""
    from tode.data.preprocess import Preprocessing
    from tode.models import build_model, save_checkpoint

    torch.manual_seed(5)
    teacher = build_model("tode", mask_head=True, init_depth=0.9).eval()
    save_checkpoint(teacher, path, Preprocessing(size=size, depth_range=(0.3, 1.5),
                                                 rgb_resize="area"))
    return teacher


def test_distillation_moves_the_student_to_the_teacher_and_saves_the_student_alone(
        tmp_path: Path, fixture_root: Path) -> None:
    """With the labels' weight 0 the student learns the teacher's outputs: its distance to
    them falls; the checkpoint holds the student's weights only."""
    from tode.data import collate, open_dataset
    from tode.engine.train import build_module
    from tode.models import split_output

    teacher = _teacher(tmp_path / "teacher.safetensors")
    raw = _head_config(tmp_path / "run")
    raw["model"]["options"] |= STUDENT_WIDTHS
    raw["trainer"] |= {"epochs": 6, "max_steps": 12, "val_every_n_epochs": 6}
    raw["data"]["augment"] = False
    raw["optim"] = {"lr": 3e-3, "weight_decay": 0.0}
    raw["distill"] = {"teacher": str(tmp_path / "teacher.safetensors"), "label_weight": 0.0}
    config = config_from_dict(raw)
    frames = open_dataset("transcg", fixture_root, "train", size=SIZE, camera="d435",
                          depth_range=(0.3, 1.5), mask_policy="objects")
    batch = collate([frames[i] for i in range(len(frames))])
    with torch.no_grad():
        t_depth, t_logit = split_output(teacher(batch["rgb"], batch["depth"]))

    def distance(student: torch.nn.Module) -> tuple[float, float]:
        with torch.no_grad():
            depth, logit = split_output(student.eval()(batch["rgb"], batch["depth"]))
        return ((depth - t_depth).abs().mean().item(),
                (torch.sigmoid(logit) - torch.sigmoid(t_logit)).abs().mean().item())

    torch.manual_seed(config.seed)
    before = distance(build_module(config).model)
    result = train(config, {"fixture": fixture_root}, progress=False)
    student = load_checkpoint(result.last_checkpoint)
    after = distance(student)
    assert after[0] < 0.5 * before[0] and after[1] < before[1]
    state = _ckpt(result.last_checkpoint)["state_dict"]
    assert set(state) == {f"model.{key}" for key in student.state_dict()}
    header = (tmp_path / "run" / "csv" / "version_0" / "metrics.csv").read_text().split("\n")[0]
    assert "train/distill_depth_step" in header and "train/distill_mask_step" in header


def test_a_teacher_of_another_preprocessing_or_without_a_head_is_refused(
        tmp_path: Path) -> None:
    from tode.engine.train import build_module
    from tode.models import build_model, save_checkpoint

    _teacher(tmp_path / "wide.safetensors", size=(96, 64))
    raw = _head_config(tmp_path / "run")
    raw["distill"] = {"teacher": str(tmp_path / "wide.safetensors")}
    with pytest.raises(InputError, match=r"wide\.safetensors: the teacher was trained with"):
        build_module(config_from_dict(raw))
    headless = build_model("tode")
    save_checkpoint(headless, tmp_path / "headless.safetensors",
                    build_module(config_from_dict(_head_config(tmp_path / "x"))).model
                    .preprocessing)
    raw["distill"] = {"teacher": str(tmp_path / "headless.safetensors")}
    with pytest.raises(InputError, match="has no transparency head"):
        build_module(config_from_dict(raw))
