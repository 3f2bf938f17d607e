"""The MET / MISSED logic of issue #31's target table (benchmarks/pretrained.py), on
hand-made arrays: each target just met, just missed, and its NO DATA case."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
from pretrained import (
    BY_EYE,
    MET,
    MISSED,
    NO_DATA,
    TARGET_KEPT_SHARE,
    has_glass,
    kept_exactly_target,
    mask_iou_target,
    mask_overlay,
    mask_share_target,
    outside_rmse_target,
    real_mask_target,
    real_masked_rmse_target,
    real_outside_target,
    split_folders,
)

#: the transcg protocol's size: no resampling of the real-frame arrays before scoring
H, W = 240, 320
TABLE_M = 0.6


def _mask() -> np.ndarray:
    """(H,W) bool: a 100x100 square."""
    mask = np.zeros((H, W), bool)
    mask[50:150, 100:200] = True
    return mask


def _prob_with_iou(mask: np.ndarray, rows: int) -> np.ndarray:
    """A probability marking ``rows`` rows of the 100-row square ``mask``: IoU rows/100."""
    prob = np.zeros(mask.shape, np.float32)
    prob[50:50 + rows, 100:200] = 0.9
    return prob


def test_mask_iou_target() -> None:
    mask = _mask()[None]
    assert mask_iou_target(_prob_with_iou(mask[0], 80)[None], mask, "x").verdict == MET
    missed = mask_iou_target(_prob_with_iou(mask[0], 79)[None], mask, "x")
    assert missed.verdict == MISSED and abs(missed.value - 0.79) < 1e-9
    assert mask_iou_target(None, mask, "x").verdict == MISSED  # no head
    assert mask_iou_target(np.zeros((1, H, W), np.float32), np.zeros_like(mask),
                           "x").verdict == NO_DATA


def _completed(gt: np.ndarray, mask: np.ndarray, error_m: float) -> np.ndarray:
    """``gt`` off by ``error_m`` metres, badly wrong in the holes (the first ten rows) and
    on ``mask``, where the outside-mask target does not look."""
    out = gt + np.float32(error_m)
    out[:, :10] = 5.0
    out[mask] = 9.0
    return out


def test_outside_rmse_target_compares_with_the_raw_depth_on_its_valid_pixels() -> None:
    mask = _mask()[None]
    gt = np.full((1, H, W), TABLE_M, np.float32)
    raw = gt + np.float32(0.01)
    raw[0, :10] = 0  # holes: not scored
    met = outside_rmse_target(_completed(gt, mask, 0.0109), raw, gt, mask, "x")
    assert met.verdict == MET and abs(met.value - 1.09) < 1e-3
    assert outside_rmse_target(_completed(gt, mask, 0.0111), raw, gt, mask,
                               "x").verdict == MISSED
    assert outside_rmse_target(gt, raw, gt, np.ones_like(mask), "x").verdict == NO_DATA


def test_kept_exactly_target_counts_bit_exact_valid_raw_pixels() -> None:
    raw = np.full((1, 10, 11), TABLE_M, np.float32)
    raw[0, :, 10] = 0  # holes, filled: not counted
    depth = raw.copy()
    depth[0, :, 10] = TABLE_M
    depth[0, 0, 0] = np.nextafter(np.float32(TABLE_M), np.float32(1))  # one ulp off
    met = kept_exactly_target(depth, raw, "x")  # 99 of the 100 valid pixels kept
    assert met.verdict == MET and met.value == TARGET_KEPT_SHARE
    depth[0, 0, 1] = depth[0, 0, 0]
    assert kept_exactly_target(depth, raw, "x").verdict == MISSED
    assert kept_exactly_target(depth, np.zeros_like(raw), "x").verdict == NO_DATA


def test_real_mask_target_needs_the_iou_and_twice_the_holes_iou() -> None:
    mask = _mask()
    raw = np.full((H, W), TABLE_M, np.float32)
    raw[50:80, 100:200] = 0  # the sensor's holes: IoU 0.3 with the mask
    assert real_mask_target(_prob_with_iou(mask, 60), raw, mask, "x").verdict == MET
    assert real_mask_target(_prob_with_iou(mask, 59), raw, mask, "x").verdict == MISSED
    raw[50:85, 100:200] = 0  # holes' IoU 0.35: 0.7 needed
    row = real_mask_target(_prob_with_iou(mask, 65), raw, mask, "x")
    assert row.verdict == MISSED and "0.350" in row.figure
    assert real_mask_target(None, raw, mask, "x").verdict == MISSED


def test_real_masked_rmse_target_must_be_below_every_floor() -> None:
    mask = _mask()
    gt = np.full((H, W), TABLE_M, np.float32)
    depth = gt + np.float32(0.01)
    met = real_masked_rmse_target(depth, {"nearest": 0.02, "fill-missing": 0.0101}, gt,
                                  mask, "x")
    assert met.verdict == MET and abs(met.value - 0.01) < 1e-6
    assert real_masked_rmse_target(depth, {"nearest": 0.02, "fill-missing": 0.0099}, gt,
                                   mask, "x").verdict == MISSED


def test_real_outside_target_allows_three_mm_over_the_raw_depth() -> None:
    mask = _mask()
    gt = np.full((H, W), TABLE_M, np.float32)
    raw = gt.copy()
    raw[:5] = 0
    assert real_outside_target(gt + np.float32(0.0029), raw, gt, mask, "x").verdict == MET
    assert real_outside_target(gt + np.float32(0.0031), raw, gt, mask, "x").verdict == MISSED
    assert real_outside_target(gt, np.zeros_like(raw), gt, mask, "x").verdict == NO_DATA


def test_the_d415_row_is_left_to_a_person_with_the_share_marked() -> None:
    prob = _prob_with_iou(_mask(), 48)  # 4,800 of 76,800 pixels
    row = mask_share_target(prob, "d415", "out/p.png")
    assert row.verdict == BY_EYE and row.value == 4800 / (H * W) and "out/p.png" in row.figure
    overlay = mask_overlay(np.full((H, W, 3), 128, np.uint8), prob)
    assert overlay.shape == (H, W, 3) and overlay.dtype == np.uint8
    assert (overlay[60, 150] != 128).any() and (overlay[200, 10] == 128).all()


def test_split_folders_takes_glass_free_scenes_and_empty_splits(tmp_path: Path) -> None:
    scenes = {1: {"has_glass": True}, 2: {"has_glass": False},
              3: {"objects": [{"transparent": False}]}}  # a set from before has_glass
    for sid, meta in scenes.items():
        (tmp_path / f"scene{sid}" / "0").mkdir(parents=True)
        (tmp_path / f"scene{sid}" / "metadata.json").write_text(json.dumps(meta))
    (tmp_path / "metadata.json").write_text(json.dumps({"test_known_d435": [1, 2, 3]}))
    assert not has_glass(scenes[3])
    assert len(split_folders(tmp_path, "test_known_d435")) == 3
    assert split_folders(tmp_path, "test_known_d435", glass_free=True) == [
        tmp_path / "scene2" / "0", tmp_path / "scene3" / "0"]
    assert split_folders(tmp_path, "test_novel_d435") == []


def test_the_student_verdict_needs_both_bars_on_a_split() -> None:
    from student_verdict import verdict

    teacher = {"rmse": 0.040, "mask_iou": 0.50}
    # just inside 1.05x and 0.03
    assert verdict({"rmse": 0.0419, "mask_iou": 0.471}, teacher)["passes"]
    assert not verdict({"rmse": 0.0421, "mask_iou": 0.50}, teacher)["passes"]
    assert not verdict({"rmse": 0.030, "mask_iou": 0.46}, teacher)["passes"]
    figures = verdict({"rmse": 0.042, "mask_iou": 0.48}, teacher)
    assert np.isclose(figures["rmse_ratio"], 1.05) and np.isclose(figures["iou_drop"], 0.02)


def test_the_mask_variants_change_one_input_each() -> None:
    from mask_variants import HUE_TURN_DEG, variants

    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (6, 8, 3), dtype=np.uint8)
    rgb[0, 0] = (255, 0, 0)  # pure red: hue 0
    depth = rng.integers(300, 900, (6, 8)).astype(np.uint16)
    depth[1, 1] = 0
    out = variants(rgb, depth)
    assert list(out) == ["as captured", "grey", f"hue +{HUE_TURN_DEG} deg", "depth flat"]
    grey, grey_depth = out["grey"]
    assert (grey == grey[..., :1]).all() and grey_depth is depth
    hue, _ = out[f"hue +{HUE_TURN_DEG} deg"]
    assert tuple(hue[0, 0]) == (0, 255, 0)  # red turned by 120 degrees is green
    colour, flat = out["depth flat"]
    assert colour is rgb and (flat == int(np.median(depth[depth > 0]))).all()
