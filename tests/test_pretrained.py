"""The bundled pretrained model: found by name with no download, loaded by
``DepthCompleter.from_pretrained`` and used by ``tode complete`` without ``--checkpoint``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

import tode
from tode.deploy import DepthCompleter
from tode.errors import InputError
from tode.pretrained import BUNDLED, DEFAULT_PRETRAINED, pretrained_path

ROOT = Path(__file__).resolve().parents[1]
#: the issue's limit on the package's model file
MAX_BUNDLED_BYTES = 25 * 2**20
H, W = 120, 160


def _frame() -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A table plane at 0.6 m with a hole where a glass would be; K for 160x120."""
    rng = np.random.default_rng(0)
    rgb = rng.integers(90, 140, (H, W, 3), dtype=np.uint8)
    depth_mm = np.full((H, W), 600, dtype=np.uint16)
    depth_mm[40:80, 60:100] = 0
    K = np.array([[110.0, 0, 79.5], [0, 110.0, 59.5], [0, 0, 1]])
    return rgb, depth_mm, K


def test_the_default_is_listed_first_and_within_the_size_limit() -> None:
    # that the wheel holds every bundled file: tests/test_packaging.py builds one
    assert tode.list_pretrained()[0] == DEFAULT_PRETRAINED
    assert set(tode.list_pretrained()) == set(BUNDLED)
    for name in BUNDLED:
        path = pretrained_path(name)
        assert path.suffix == ".safetensors" and path.stat().st_size <= MAX_BUNDLED_BYTES


def test_the_default_is_tode_synth_160_with_a_head_and_its_depth_network_unchanged() -> None:
    """The card's claim: the default's depth is tode-synth-160's bit for bit, because every
    weight and BatchNorm statistic but the transparency head's is tode-synth-160's."""
    from safetensors.torch import load_file

    from tode.models.tode_trans import MASK_HEAD_MODULE

    default = load_file(pretrained_path())
    plain = load_file(pretrained_path("tode-synth-160"))
    head = {k for k in default if k.startswith(MASK_HEAD_MODULE + ".")}
    assert head and set(default) - head == set(plain)
    assert all(torch.equal(default[k], plain[k]) for k in plain)


def test_an_unknown_name_names_the_bundled_ones() -> None:
    with pytest.raises(InputError, match=DEFAULT_PRETRAINED):
        pretrained_path("no-such-model")


def test_from_pretrained_completes_a_hole_with_a_plausible_depth() -> None:
    completer = DepthCompleter.from_pretrained()
    assert completer.size == (160, 120) and completer.rgb_resize == "area"
    rgb, depth_mm, K = _frame()
    out = completer.complete(rgb, depth_mm, K=K, depth_scale=1000)
    assert out.depth.shape == (H, W) and np.isfinite(out.depth).all()
    # the hole lies in a flat table at 0.6 m: the completion must not leave it empty or
    # put it metres away
    hole = out.depth[45:75, 65:95]
    assert (hole > 0.3).all() and abs(float(np.median(hole)) - 0.6) < 0.15


def test_tode_complete_without_checkpoint_uses_the_bundled_model(tmp_path: Path) -> None:
    rgb, depth_mm, _ = _frame()
    cv2.imwrite(str(tmp_path / "c_Color.png"), rgb[..., ::-1])
    cv2.imwrite(str(tmp_path / "c_Depth.png"), depth_mm)
    out = tmp_path / "out"
    run = subprocess.run([sys.executable, "-m", "tode.cli", "complete", "--rgb",
                          str(tmp_path / "c_Color.png"), "--depth", str(tmp_path / "c_Depth.png"),
                          "--out", str(out), "--no-viz"], capture_output=True, text=True,
                         timeout=300)
    assert run.returncode == 0, run.stderr
    assert f"using the bundled model {DEFAULT_PRETRAINED}" in run.stderr
    completed = cv2.imread(str(out / "c_depth.png"), cv2.IMREAD_UNCHANGED)
    assert completed.dtype == np.uint16 and (completed[45:75, 65:95] > 300).all()
    # the default has the transparency head: its mask is written beside the depth
    assert (out / "c_mask.png").is_file()
    # a bundled name given to --checkpoint works the same
    run = subprocess.run([sys.executable, "-m", "tode.cli", "complete", "--checkpoint",
                          DEFAULT_PRETRAINED, "--rgb", str(tmp_path / "c_Color.png"), "--depth",
                          str(tmp_path / "c_Depth.png"), "--out", str(tmp_path / "out2"),
                          "--no-viz"], capture_output=True, text=True, timeout=300)
    assert run.returncode == 0, run.stderr


# ---------------------------------------------------------------- weights tied to the card
RESULTS = ROOT / "benchmarks" / "results" / "pretrained" / "results.json"
CARD = ROOT / "docs" / "pretrained.md"


def _results() -> dict:
    import json

    return json.loads(RESULTS.read_text())


def test_the_shipped_weights_are_the_ones_the_model_card_measured() -> None:
    """benchmarks/pretrained.py records the benchmarked bundled file's SHA-256 with its
    figures: new weights without a new benchmark run (and model card) fail here."""
    import hashlib

    results = _results()
    digest = hashlib.sha256((ROOT / results["checkpoint"]).read_bytes()).hexdigest()
    assert digest == results["weights_sha256"]
    assert (ROOT / results["checkpoint"]).parent == pretrained_path().parent  # a bundled file


def test_a_model_card_figure_recomputed_on_the_committed_fixture() -> None:
    """The model card's fixture row, recomputed from the shipped weights on the four
    committed frames (tests/fixtures/pretrained-card, one novel-shape frame per sensor
    profile): masked RMSE and mask IoU as benchmarks/pretrained.py computes them, through
    the evaluation code (not the benchmark)."""
    from tode.data import open_dataset
    from tode.engine.evaluate import evaluate, model_method
    from tode.models import load_checkpoint

    results = _results()
    fixture = results["fixture"]
    model = load_checkpoint(ROOT / results["checkpoint"])
    dataset = open_dataset("transcg", ROOT / fixture["dir"], fixture["split"],
                           preprocessing=model.preprocessing, limit_gt=False, camera="d435")
    assert len(dataset) == fixture["frames"] == 4
    method = model_method(model, "tode")
    summary = evaluate(method, dataset, "transcg", batch_size=4, progress=False).summary
    assert summary["rmse"] == pytest.approx(fixture["rmse"], rel=1e-3)
    assert f"{fixture['rmse']:.4f}" in CARD.read_text()
    # a model with the head: its mask figure too (the depth alone does not tie the head's
    # weights when the rest of the network is another model's, frozen)
    assert ("mask_iou" in fixture) == ("mask_iou" in summary)
    if "mask_iou" in fixture:
        assert summary["mask_iou"] == pytest.approx(fixture["mask_iou"], abs=1e-3)
        assert f"{fixture['mask_iou']:.4f}" in CARD.read_text()


def test_a_checkpoint_argument_takes_a_bundled_name(tmp_path: Path,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    from tode.pretrained import checkpoint_path

    assert checkpoint_path("tode-synth-160") == pretrained_path("tode-synth-160")
    assert checkpoint_path("runs/x/best.ckpt") == Path("runs/x/best.ckpt")
    monkeypatch.chdir(tmp_path)
    (tmp_path / "tode-synth-160").write_bytes(b"")  # a file of that name wins
    assert checkpoint_path("tode-synth-160") == Path("tode-synth-160")


def test_tode_eval_scores_the_bundled_default_by_name(tmp_path: Path) -> None:
    """``tode eval --checkpoint tode-synth-160-mask`` on the committed fixture: the card's
    fixture figures (depth and mask) in its metrics.json."""
    import json

    from tode.engine import cli_eval

    fixture = _results()["fixture"]
    assert cli_eval.main(["--checkpoint", DEFAULT_PRETRAINED, "--dataset",
                          f"transcg:{ROOT / fixture['dir']}:{fixture['split']}",
                          "--dataset-option", "camera=d435", "--protocol", "transcg", "--out",
                          str(tmp_path), "--no-progress"]) == 0
    written = json.loads((tmp_path / "metrics.json").read_text())
    scores = written["methods"][DEFAULT_PRETRAINED]
    assert scores["rmse"] == pytest.approx(fixture["rmse"], rel=1e-3)
    assert scores["mask_iou"] == pytest.approx(fixture["mask_iou"], abs=1e-3)
