"""The low-precision modes against float32, on trained weights and realistic frames.

Random weights give near-constant outputs that hide low-precision errors, and noise frames
say nothing about accuracy, so these tests run the bundled default (``tode-synth-160``'s
network with the transparency head; its depth, scored here under policy ``replace``, is
``tode-synth-160``'s, which ``modes.json`` measured) on the committed fixture
``tests/fixtures/pretrained-card`` (four 160x120 ``tode synth`` frames with ground truth
and mask) and compare each mode's output with the float32 output of
the same frames.

The check a mode must pass is derived from what ``benchmarks/speed.py`` recorded in
``modes.json`` (200 novel-shape frames): the masked RMSE may move by at most
:data:`tode.deploy.modes.RMSE_CHANGE_PCT`, and no pixel by more than
:data:`MAX_DIFF_MARGIN` times the largest single-pixel move of any mode recorded as
accuracy-preserving. A first test proves the check can fail: it rebuilds every recorded
mode's RMSE change on the fixture and must reach the recorded verdict, OpenVINO f16's
+978% included.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest

from tode.data.io import read_depth_png_units, read_rgb
from tode.deploy import DepthCompleter
from tode.deploy.modes import RMSE_CHANGE_PCT, measured_modes
from tode.metrics import compute_metrics

FIXTURE = Path(__file__).resolve().parent / "fixtures" / "pretrained-card"
PROTOCOL = "transcg"
MM_PER_M = 1000.0
#: headroom over the largest single-pixel move of an accuracy-preserving recorded mode:
#: four frames are not the benchmark's 200, and CPUs round bf16 products differently
MAX_DIFF_MARGIN = 2.0
#: OpenVINO's name of each precision among the CPU's OPTIMIZATION_CAPABILITIES
OPENVINO_CAPABILITY = {"bf16": "BF16", "f16": "FP16"}


@dataclass(frozen=True)
class Frames:
    """The fixture: colour (N,H,W,3) uint8, raw depth (N,H,W) uint16 mm, GT (N,H,W)
    metres (0 = invalid) and the transparent mask (N,H,W) bool."""

    rgb: np.ndarray
    raw_mm: np.ndarray
    gt: np.ndarray
    mask: np.ndarray


@dataclass(frozen=True)
class Verdict:
    """A mode's output against float32's: masked RMSE change (% of float32's) and the
    largest single-pixel difference (metres)."""

    rmse_change_pct: float
    max_diff_m: float

    @property
    def keeps_accuracy(self) -> bool:
        return abs(self.rmse_change_pct) <= RMSE_CHANGE_PCT and self.max_diff_m <= MAX_DIFF_M


def _max_good_diff_m() -> float:
    records = measured_modes()["modes"]
    return MAX_DIFF_MARGIN * max(r["max_diff_m"] for name, r in records.items()
                                 if r["accuracy_preserving"] and name.split("-")[-1] in FLOATS)


#: the precisions whose pixel moves bound the check (int8, which moves single pixels
#: further while keeping the masked metrics, is judged by benchmarks/speed.py alone)
FLOATS = ("f32", "bf16", "f16")
#: the largest single-pixel move (metres) the check allows: 2 x modes.json's 1.75 cm
MAX_DIFF_M = _max_good_diff_m()


def _read_frames() -> Frames:
    folders = sorted(FIXTURE.glob("scene*/0"))
    assert len(folders) == 4, folders
    rgb = np.stack([read_rgb(f / "rgb1.png") for f in folders])
    raw_mm = np.stack([read_depth_png_units(f / "depth1.png") for f in folders])
    gt = np.stack([read_depth_png_units(f / "depth1-gt.png") for f in folders]) / MM_PER_M
    mask = np.stack([cv2.imread(str(f / "depth1-gt-mask.png"), cv2.IMREAD_UNCHANGED) > 0
                     for f in folders])
    return Frames(rgb, raw_mm, gt.astype(np.float32), mask)


def _complete(completer: DepthCompleter, frames: Frames) -> np.ndarray:
    """The network's depth (policy ``replace``: nothing kept from the raw depth), metres."""
    return np.stack([completer.complete(rgb, raw, depth_scale=MM_PER_M, policy="replace").depth
                     for rgb, raw in zip(frames.rgb, frames.raw_mm, strict=True)])


def check(pred: np.ndarray, reference: np.ndarray, frames: Frames) -> Verdict:
    """``pred`` against the float32 ``reference`` (both (N,H,W) metres) on the fixture."""
    rmse = compute_metrics(pred, frames.gt, frames.mask, PROTOCOL)["rmse"]
    rmse_f32 = compute_metrics(reference, frames.gt, frames.mask, PROTOCOL)["rmse"]
    return Verdict(100 * (rmse / rmse_f32 - 1), float(np.abs(pred - reference).max()))


@pytest.fixture(scope="module")
def frames() -> Frames:
    return _read_frames()


@pytest.fixture(scope="module")
def f32(frames: Frames) -> np.ndarray:
    return _complete(DepthCompleter.from_pretrained(mode="torch-f32"), frames)


def test_the_check_reaches_every_verdict_modes_json_records(frames: Frames,
                                                            f32: np.ndarray) -> None:
    # each recorded mode's error, rebuilt on the fixture: float32's error against GT
    # scaled by the recorded RMSE change (on valid GT; elsewhere float32's output)
    valid = frames.gt > 0
    assert MAX_DIFF_M < 0.05 and frames.mask.any()
    recorded = measured_modes()["modes"]
    assert not recorded["openvino-f16"]["accuracy_preserving"]
    for name, record in recorded.items():
        if name.split("-")[-1] not in FLOATS:  # int8's verdict includes the real frame
            continue
        scale = 1 + record["rmse_change_pct"] / 100
        rebuilt = np.where(valid, frames.gt + (f32 - frames.gt) * scale, f32)
        verdict = check(rebuilt, f32, frames)
        assert verdict.rmse_change_pct == pytest.approx(record["rmse_change_pct"], abs=1e-3)
        assert verdict.keeps_accuracy == record["accuracy_preserving"], (name, verdict)


def test_torch_bf16_keeps_accuracy_on_trained_weights(frames: Frames, f32: np.ndarray) -> None:
    got = _complete(DepthCompleter.from_pretrained(mode="torch-bf16"), frames)
    assert got.dtype == np.float32
    verdict = check(got, f32, frames)
    assert verdict.max_diff_m > 0, "bf16 gave float32's output bit for bit: not bf16"
    assert verdict.keeps_accuracy, verdict


@pytest.mark.parametrize("precision", ["bf16", "f16"])
def test_openvino_low_precision_against_float32_gives_the_recorded_verdict(
        frames: Frames, f32: np.ndarray, precision: str) -> None:
    # at the bundled model's 160x120 (at 64x48 OpenVINO 2026.4's CPU f16 compile_model died
    # with SIGFPE on a Sapphire Rapids Xeon)
    import openvino as ov

    completer = DepthCompleter.from_pretrained(engine="openvino", precision=precision,
                                               threads=1)
    assert completer.runner.config["INFERENCE_PRECISION_HINT"] == precision
    verdict = check(_complete(completer, frames), f32, frames)
    capabilities = ov.Core().get_property("CPU", "OPTIMIZATION_CAPABILITIES")
    # where OpenVINO does not list the precision among the CPU's capabilities it falls back
    # to float32 or emulates it, which must keep accuracy; where it does, the mode must
    # give what modes.json records (f16: loses accuracy)
    native = OPENVINO_CAPABILITY[precision] in capabilities
    expected = (measured_modes()["modes"][f"openvino-{precision}"]["accuracy_preserving"]
                if native else True)
    assert verdict.keeps_accuracy == expected, (precision, capabilities, verdict)
