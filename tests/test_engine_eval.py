"""Evaluation: the non-learned floors on hand-computable frames, and `tode eval`'s files.

On the fixture (test_engine_fixtures.py) the object is at 0.6 m on a 0.8 m plane; the
raw depth reads 0.7 m on the object's left half and nothing on its right half. So:
raw is scored on half the mask with error 0.1 m; nearest and inpaint fill the object with
the plane's 0.8 m, error 0.2 m.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
import torch
from test_engine_fixtures import OBJECT_M, PLANE_M, RAW_ERROR_M, SIZE, write_transcg

from tode.data import open_dataset
from tode.data.preprocess import Preprocessing
from tode.engine import cli_eval
from tode.engine.evaluate import Method, evaluate, fill_method, format_table, model_method
from tode.engine.fills import inpaint_fill, nearest_fill
from tode.errors import InputError
from tode.models import build_model, save_checkpoint

#: Telea inpainting of a constant border is constant only to within a few millimetres
INPAINT_TOL_M = 3e-3


@pytest.fixture(scope="module")
def root(tmp_path_factory: pytest.TempPathFactory) -> Path:
    return write_transcg(tmp_path_factory.mktemp("eval") / "fixture")


def _test_set(root: Path):
    return open_dataset("transcg", root, "test", camera="d435", depth_range=None)


def test_fills_on_a_hand_made_frame() -> None:
    depth = np.full((6, 8), 0.8, np.float32)
    depth[0, 0] = 0.5
    mask = np.zeros((6, 8), bool)
    mask[2:4, 2:5] = True
    depth[5, 7] = 0.0
    near = nearest_fill(depth, mask)
    assert np.allclose(near[mask], 0.8) and near[5, 7] == pytest.approx(0.8)
    assert near[0, 0] == pytest.approx(0.5)  # known pixels stay
    filled = inpaint_fill(depth, mask)
    assert np.abs(filled[mask] - 0.8).max() < INPAINT_TOL_M + 0.05
    assert not nearest_fill(np.zeros((4, 4), np.float32), mask[:4, :4]).any()


def test_floors_score_as_computed_by_hand(root: Path) -> None:
    dataset = _test_set(root)
    raw = evaluate(fill_method("raw", depth_range=(0.3, 1.5)), dataset, "transcg",
                   progress=False).summary
    assert raw["frames"] == 4 and raw["empty_frames"] == 0
    assert raw["rmse"] == pytest.approx(RAW_ERROR_M, abs=1e-6)
    assert raw["mae"] == pytest.approx(RAW_ERROR_M, abs=1e-6)
    assert raw["rel"] == pytest.approx(RAW_ERROR_M / OBJECT_M, abs=1e-6)
    assert (raw["delta_105"], raw["delta_110"], raw["delta_125"]) == (0.0, 0.0, 100.0)
    assert raw["coverage"] == pytest.approx(50.0)
    error = PLANE_M - OBJECT_M
    nearest = evaluate(fill_method("nearest"), dataset, "transcg", progress=False).summary
    assert nearest["rmse"] == pytest.approx(error, abs=1e-6)
    assert nearest["rel"] == pytest.approx(error / OBJECT_M, abs=1e-6)
    assert nearest["delta_125"] == 0.0 and "coverage" not in nearest
    inpaint = evaluate(fill_method("inpaint"), dataset, "transcg", progress=False).summary
    assert inpaint["rmse"] == pytest.approx(error, abs=INPAINT_TOL_M)
    table = format_table({"raw": raw, "nearest": nearest}, "transcg")
    assert "protocol transcg" in table and "coverage 50.0%" in table
    assert "0.1000" in table and "0.2000" in table


def test_input_range_limits_the_raw_floor(root: Path) -> None:
    # the raw object reading (0.7 m) lies outside [0.75, 1.5]: nothing left to score there
    raw = evaluate(fill_method("raw", depth_range=(0.75, 1.5)), _test_set(root), "transcg",
                   progress=False).summary
    assert raw["frames"] == 0 and raw["empty_frames"] == 4 and raw["coverage"] == 0.0


def test_tode_eval_writes_table_json_csv_and_report(root: Path, tmp_path: Path,
                                                    capsys: pytest.CaptureFixture) -> None:
    out = tmp_path / "out"
    code = cli_eval.main(["--fill", "nearest", "--dataset", f"transcg:{root}:test",
                          "--dataset-option", "camera=d435", "--protocol", "transcg",
                          "--size", f"{SIZE[0]}x{SIZE[1]}", "--out", str(out), "--report",
                          "--report-frames", "2", "--no-progress"])
    assert code == 0
    printed = capsys.readouterr().out
    assert "protocol transcg" in printed and "nearest" in printed and "0.2000" in printed
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["protocol"] == "transcg"
    assert doc["methods"]["nearest"]["rmse"] == pytest.approx(0.2, abs=1e-6)
    assert doc["methods"]["nearest"]["frames"] == 4
    rows = list(csv.DictReader((out / "frames.csv").open()))
    assert len(rows) == 4 and {r["method"] for r in rows} == {"nearest"}
    assert float(rows[0]["rmse"]) == pytest.approx(0.2, abs=1e-6)
    page = (out / "report.html").read_text()
    assert "<table>" in page and "transcg" in page
    panels = sorted((out / "panels").glob("*.png"))
    assert len(panels) == 2 and all(f'src="panels/{p.name}"' in page for p in panels)


def test_tode_eval_reads_a_safetensors_checkpoint(root: Path, tmp_path: Path) -> None:
    weights = tmp_path / "m.safetensors"
    torch.manual_seed(0)
    save_checkpoint(build_model("tode"), weights,
                    Preprocessing(size=SIZE, depth_range=(0.3, 1.5)))
    out = tmp_path / "out"
    assert cli_eval.main(["--checkpoint", str(weights), "--dataset", f"transcg:{root}:test",
                          "--dataset-option", "camera=d435", "--protocol", "tode",
                          "--out", str(out), "--no-progress"]) == 0
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["protocol"] == "tode" and doc["size"] == list(SIZE)
    assert doc["methods"]["m"]["frames"] == 4
    assert not any(k.startswith("mask_") for k in doc["methods"]["m"])  # no head, no scores
    assert "mask_iou" not in (out / "frames.csv").read_text()


def test_tode_eval_limits_the_input_depth_once(root: Path, tmp_path: Path,
                                               monkeypatch: pytest.MonkeyPatch) -> None:
    """The reader limits each frame's input depth to the model's range and GT to its
    finite values, and nothing limits either again; the scores are those of the model on
    the input depth limited to that range."""
    from tode.data import preprocess
    from tode.engine import evaluate as evaluate_module
    from tode.models import load_checkpoint

    weights = tmp_path / "m.safetensors"
    torch.manual_seed(0)
    depth_range = (0.75, 1.5)  # cuts the fixture's raw depth
    save_checkpoint(build_model("tode"), weights,
                    Preprocessing(size=SIZE, depth_range=depth_range))
    calls: list[tuple[float, float] | None] = []
    limit_depth = preprocess.limit_depth

    def counted(depth: np.ndarray, limits: tuple[float, float] | None) -> np.ndarray:
        calls.append(limits)
        return limit_depth(depth, limits)

    monkeypatch.setattr(preprocess, "limit_depth", counted)
    monkeypatch.setattr(evaluate_module, "limit_depth", counted)
    out = tmp_path / "out"
    assert cli_eval.main(["--checkpoint", str(weights), "--dataset", f"transcg:{root}:test",
                          "--dataset-option", "camera=d435", "--protocol", "transcg",
                          "--batch-size", "1", "--out", str(out), "--no-progress"]) == 0
    frames = 4
    assert calls.count(depth_range) == frames  # each frame's input depth, once
    assert calls.count(None) == frames  # each frame's GT: finite values only
    assert len(calls) == 2 * frames
    monkeypatch.undo()
    unlimited = open_dataset("transcg", root, "test", camera="d435", size=SIZE,
                             depth_range=None)
    expected = evaluate(model_method(load_checkpoint(weights), "m", depth_range=depth_range),
                        unlimited, "transcg", batch_size=1, progress=False).summary
    got = json.loads((out / "metrics.json").read_text())["methods"]["m"]
    assert got["frames"] == expected["frames"] == frames
    for key in ("rmse", "rel", "mae"):
        assert got[key] == pytest.approx(expected[key], rel=1e-6), key


def test_bad_dataset_argument_is_named(root: Path) -> None:
    with pytest.raises(InputError, match="KIND:ROOT"):
        cli_eval.main(["--fill", "raw", "--dataset", "transcg", "--protocol", "transcg"])
    with pytest.raises(InputError, match="nope"):
        cli_eval.main(["--fill", "raw", "--dataset", f"transcg:{root}:nope",
                       "--dataset-option", "camera=d435", "--protocol", "transcg"])


def _box_logit_method(skip_index: int) -> Method:
    """A method predicting the GT depth and a transparency mask made by hand from each
    frame's object box (left, top, right, bottom): columns left - 4 .. left + 8 of its rows,
    i.e. 8 x 12 pixels inside the object and 4 x 12 beside it; nothing for frame
    ``skip_index``."""
    def predict(batch: dict) -> torch.Tensor:
        logit = torch.full_like(batch["depth_gt"], -5.0)
        for i, meta in enumerate(batch["meta"]):
            if meta["index"] == skip_index:
                continue
            rows, cols = torch.nonzero(batch["mask"][i, 0], as_tuple=True)
            top, bottom, left = int(rows.min()), int(rows.max()) + 1, int(cols.min())
            logit[i, 0, top:bottom, left - 4:left + 8] = 5.0
        return torch.cat([batch["depth_gt"], logit], dim=1)

    return Method("head", predict)


def test_mask_scores_per_frame_and_pooled_as_computed_by_hand(root: Path) -> None:
    dataset = _test_set(root)
    result = evaluate(_box_logit_method(skip_index=0), dataset, "transcg", keep={0, 1},
                      progress=False)
    # frames 1-3: tp 8x12 = 96, fp 4x12 = 48, fn 8x12 = 96 (x25 at the protocol's 320x240,
    # which every ratio cancels); frame 0: fn 16x12 = 192 and nothing else
    tp, fp, fn = 96, 48, 96
    by_hand = {"mask_iou": tp / (tp + fp + fn), "mask_f1": 2 * tp / (2 * tp + fp + fn),
               "mask_precision": tp / (tp + fp), "mask_recall": tp / (tp + fn)}
    assert by_hand["mask_iou"] == pytest.approx(0.4)
    for row in result.rows[1:]:
        assert {k: row[k] for k in by_hand} == pytest.approx(by_hand)
    first = result.rows[0]
    assert (first["mask_iou"], first["mask_f1"], first["mask_recall"]) == (0.0, 0.0, 0.0)
    assert np.isnan(first["mask_precision"])  # nothing predicted
    # pooled over every pixel of the 4 frames, not the mean of the frames' scores
    tp, fp, fn = 3 * 96, 3 * 48, 3 * 96 + 192
    pooled = {"mask_iou": tp / (tp + fp + fn), "mask_f1": 2 * tp / (2 * tp + fp + fn),
              "mask_precision": tp / (tp + fp), "mask_recall": tp / (tp + fn)}
    assert {k: result.summary[k] for k in pooled} == pytest.approx(pooled)
    assert result.summary["mask_iou"] != pytest.approx(np.mean([r["mask_iou"]
                                                                for r in result.rows]))
    assert result.summary["rmse"] == pytest.approx(0.0, abs=1e-6)  # the depth channel only
    sample = result.samples[1]
    assert sample.prob is not None and sample.prob.shape == sample.gt.shape
    assert sample.prob.max() > 0.99 and sample.prob.min() < 0.01
    assert result.samples[0].prob.max() < 0.01
    table = format_table({"head": result.summary}, "transcg")
    assert "Transparency mask" in table and f"{pooled['mask_iou']:.4f}" in table
    # a dataset without masks: the mask is kept for the report, not scored
    unscored = evaluate(_box_logit_method(skip_index=0), dataset, "transcg", keep={1},
                        progress=False, score_masks=False)
    assert "mask_iou" not in unscored.summary and "mask_iou" not in unscored.rows[0]
    assert unscored.samples[1].prob is not None


def test_tode_eval_of_a_mask_head_checkpoint_writes_mask_scores_and_panels(
        root: Path, tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    weights = tmp_path / "head.safetensors"
    save_checkpoint(build_model("tode", residual="filled", mask_head=True), weights,
                    Preprocessing(size=SIZE, depth_range=(0.3, 1.5)))
    out = tmp_path / "out"
    assert cli_eval.main(["--checkpoint", str(weights), "--dataset", f"transcg:{root}:test",
                          "--dataset-option", "camera=d435", "--protocol", "transcg",
                          "--out", str(out), "--report", "--report-frames", "1",
                          "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "Transparency mask" in printed
    # TransCG's default (reference) mask rule is named, with the option that scores objects
    assert "scored against TransCG's reference mask" in printed
    assert "--dataset-option mask_policy=objects" in printed
    summary = json.loads((out / "metrics.json").read_text())["methods"]["head"]
    assert all(k in summary for k in ("mask_iou", "mask_f1", "mask_precision", "mask_recall"))
    assert summary["mask_iou"] is None or 0.0 <= summary["mask_iou"] <= 1.0
    rows = list(csv.DictReader((out / "frames.csv").open()))
    assert len(rows) == 4 and "mask_f1" in rows[0]
    page = (out / "report.html").read_text()
    assert "Transparency mask" in page and "P(transparent)" not in page  # titles are in the PNG
    assert "predicted probability of transparency" in page
    assert len(list((out / "panels").glob("*.png"))) == 1
    assert cli_eval.main(["--checkpoint", str(weights), "--dataset", f"transcg:{root}:test",
                          "--dataset-option", "camera=d435", "--dataset-option",
                          "mask_policy=objects", "--protocol", "transcg", "--no-progress"]) == 0
    assert "reference mask" not in capsys.readouterr().out
