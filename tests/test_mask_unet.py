"""The U-Net transparency head (``mask_head_inputs="unet"`` / ``"unet+features"``), the
soft Dice term, and training such a head alone without the depth network's forward pass."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from test_engine_fixtures import write_transcg
from test_engine_train import _head_config

from tode.engine.config import config_from_dict
from tode.engine.train import build_module, train
from tode.errors import InputError
from tode.losses import DICE_SMOOTH, TodeLoss, soft_dice_loss
from tode.models import build_model, load_checkpoint, save_checkpoint
from tode.models.tode_trans import mask_logit_conv


def _unet(variant: str = "unet") -> torch.nn.Module:
    torch.manual_seed(3)
    return build_model("tode", residual="filled", mask_head=True,
                       mask_head_inputs=variant).eval()


@pytest.mark.parametrize("variant", ["unet", "unet+features"])
def test_unet_head_gives_a_logit_at_any_size_and_its_last_layer_is_the_logit_conv(
        variant: str) -> None:
    model = _unet(variant)
    rgb, depth = torch.rand(2, 3, 40, 56), torch.rand(2, 1, 40, 56)
    with torch.no_grad():
        out = model(rgb, depth)
    assert out.shape == (2, 2, 40, 56) and torch.isfinite(out).all()
    conv = mask_logit_conv(model)
    with torch.no_grad():
        conv.bias += 1.5  # the calibration's lever moves the logit by exactly that
        shifted = model(rgb, depth)
    torch.testing.assert_close(shifted[:, 1], out[:, 1] + 1.5)
    torch.testing.assert_close(shifted[:, 0], out[:, 0])


def test_unet_head_leaves_the_depth_alone_and_mask_logit_matches_forward() -> None:
    model = _unet()
    plain = build_model("tode", residual="filled")
    plain.load_state_dict({k: v for k, v in model.state_dict().items()
                           if not k.startswith("mask_final.")})
    plain.eval()
    rgb, depth = torch.rand(1, 3, 48, 64), torch.rand(1, 1, 48, 64)
    depth[..., :10, :20] = 0.0  # holes: the validity channel sees them
    with torch.no_grad():
        out = model(rgb, depth)
        torch.testing.assert_close(out[:, :1], plain(rgb, depth), rtol=0, atol=0)
        torch.testing.assert_close(model.mask_logit(rgb, depth), out[:, 1:], rtol=0, atol=0)
        # the head reads the raw depth's validity: filling the holes changes the logit
        filled = depth.clone()
        filled[..., :10, :20] = 0.7
        assert not torch.equal(model.mask_logit(rgb, filled)[..., :10, :20],
                               out[:, 1:, :10, :20])
    assert model.mask_head_reads_input_only
    features = _unet("unet+features")
    assert not features.mask_head_reads_input_only
    with pytest.raises(ValueError, match="reads the input only"):
        features.mask_logit(rgb, depth)


def test_unet_head_round_trips_through_safetensors(tmp_path: Path) -> None:
    model = _unet()
    save_checkpoint(model, tmp_path / "unet.safetensors")
    loaded = load_checkpoint(tmp_path / "unet.safetensors").eval()
    rgb, depth = torch.rand(1, 3, 48, 64), torch.rand(1, 1, 48, 64)
    with torch.no_grad():
        torch.testing.assert_close(loaded(rgb, depth), model(rgb, depth))


def test_soft_dice_loss_against_a_hand_computed_value() -> None:
    prob = torch.tensor([0.9, 0.2, 0.6, 0.0]).view(1, 1, 2, 2)
    target = torch.tensor([1.0, 0.0, 1.0, 1.0]).view(1, 1, 2, 2)
    valid = torch.tensor([True, True, True, False]).view(1, 1, 2, 2)
    # over the three valid pixels: intersection 0.9 + 0.6, sum of both 1.7 + 2
    expected = 1.0 - (2 * 1.5 + DICE_SMOOTH) / (3.7 + DICE_SMOOTH)
    assert soft_dice_loss(prob, target, valid).item() == pytest.approx(expected)
    # a frame without glass and without a prediction costs nothing
    empty = torch.zeros(1, 1, 2, 2)
    assert soft_dice_loss(empty, empty, valid).item() == pytest.approx(0.0)


def test_dice_weight_adds_the_dice_term_to_the_loss() -> None:
    torch.manual_seed(0)
    pred, gt = torch.rand(2, 1, 8, 8) + 0.5, torch.rand(2, 1, 8, 8) + 0.5
    mask = torch.rand(2, 1, 8, 8) > 0.7
    K = torch.tensor([[8.0, 0, 4], [0, 8.0, 4], [0, 0, 1]]).expand(2, 3, 3)
    logit = torch.randn(2, 1, 8, 8)
    base = TodeLoss(mask_weight=1.0)(pred, gt, mask, K, logit=logit)
    both = TodeLoss(mask_weight=1.0, dice_weight=0.5)(pred, gt, mask, K, logit=logit)
    dice = soft_dice_loss(torch.sigmoid(logit), mask.float(), gt >= 0.1)
    assert both["loss"].item() == pytest.approx(base["loss"].item() + 0.5 * dice.item(),
                                                rel=1e-6)
    with pytest.raises(ValueError, match="dice_weight"):
        TodeLoss(dice_weight=-1.0)


def test_dice_weight_needs_a_head() -> None:
    raw = _head_config(Path("unused"))
    raw["model"]["options"] = {}
    raw["loss"] = {"dice_weight": 1.0}
    with pytest.raises(InputError, match=r"loss\.dice_weight"):
        config_from_dict(raw)


def test_training_an_input_only_head_alone_skips_the_depth_network(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    root = write_transcg(tmp_path / "fixture")
    raw = _head_config(tmp_path / "run")
    raw["model"]["options"]["mask_head_inputs"] = "unet"
    raw["model"]["train_only"] = ["mask_final"]
    raw["loss"] = {"mask_weight": 1.0, "dice_weight": 1.0}
    assert build_module(config_from_dict(raw)).head_only
    calls = {"encoder": 0, "in_steps": 0, "steps": 0}
    from tode.engine.module import TodeModule
    from tode.models.swin import SwinEncoder

    encoder_forward, step = SwinEncoder.forward, TodeModule.training_step

    def counting(self: SwinEncoder, x: torch.Tensor) -> object:
        calls["encoder"] += 1
        return encoder_forward(self, x)

    def counted_step(self: TodeModule, batch: dict, batch_idx: int) -> torch.Tensor:
        before = calls["encoder"]
        loss = step(self, batch, batch_idx)
        calls["in_steps"] += calls["encoder"] - before
        calls["steps"] += 1
        return loss

    monkeypatch.setattr(SwinEncoder, "forward", counting)
    monkeypatch.setattr(TodeModule, "training_step", counted_step)
    result = train(config_from_dict(raw), {"fixture": root}, progress=False)
    assert result.global_step == 2 and calls["steps"] == 2
    # the training steps never ran the depth network; validation ran all of it
    assert calls["in_steps"] == 0 and calls["encoder"] > 0
    trained = load_checkpoint(result.last_checkpoint).state_dict()
    fresh = build_module(config_from_dict(raw)).model.state_dict()
    assert any(not torch.equal(trained[k], fresh[k]) for k in trained
               if k.startswith("mask_final.") and k.endswith("weight"))


def test_the_bundled_depth_network_starts_a_unet_head_under_the_smooth_fill(
        tmp_path: Path) -> None:
    from tode.engine.train import init_weights
    from tode.pretrained import pretrained_path

    raw = _head_config(tmp_path / "run")
    raw["model"]["options"] = {"residual": "filled-smooth", "mask_head": True,
                               "mask_head_inputs": "unet"}
    module = build_module(config_from_dict(raw))
    init_weights(module, "tode-synth-160")
    bundled = load_checkpoint(pretrained_path("tode-synth-160")).state_dict()
    loaded = module.model.state_dict()
    assert all(torch.equal(loaded[k], v) for k, v in bundled.items())
    # a residual that changes the weights' meaning is still refused
    raw["model"]["options"]["residual"] = "raw"
    with pytest.raises(InputError, match=r"model\.init holds"):
        init_weights(build_module(config_from_dict(raw)), "tode-synth-160")
