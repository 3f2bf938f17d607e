"""INT8 of the whole network with NNCF (tode.deploy.nncf_int8), its QDQ record
(tode.deploy.qdq_record) and the verdict rule on the validation set (tode.deploy.validation).

NNCF is in the dev extra, so these run in CI; a tiny transformer stands in for TODE-Trans
(patch embedding, one attention block with LayerNorm and Softmax, a decoder convolution
and a final head named like TODE-Trans's), so NNCF quantizes it in seconds.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from tode.data.preprocess import Preprocessing
from tode.deploy.onnx_format import ONNX_INPUTS, ONNX_MASK_OUTPUTS, onnx_metadata
from tode.deploy.validation import MASK_IOU_CHANGE, Scores, judge, pooled
from tode.errors import InputError

SIZE = (32, 24)
CHANNELS = 16
FRAMES = 6


class _Block(nn.Module):
    """Pre-norm attention and MLP over tokens (N,T,C), one head."""

    def __init__(self) -> None:
        super().__init__()
        self.norm1, self.norm2 = nn.LayerNorm(CHANNELS), nn.LayerNorm(CHANNELS)
        self.qkv, self.proj = nn.Linear(CHANNELS, 3 * CHANNELS), nn.Linear(CHANNELS, CHANNELS)
        self.fc1, self.fc2 = nn.Linear(CHANNELS, 2 * CHANNELS), nn.Linear(2 * CHANNELS, CHANNELS)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        q, k, v = self.qkv(self.norm1(x)).chunk(3, dim=-1)
        attention = torch.softmax(q @ k.transpose(1, 2) / CHANNELS ** 0.5, dim=-1)
        x = x + self.proj(attention @ v)
        return x + self.fc2(torch.relu(self.fc1(self.norm2(x))))


class _Encoder(nn.Module):
    """(N,4,h,w) -> (N,C,h/4,w/4): a patch embedding and one transformer block."""

    def __init__(self) -> None:
        super().__init__()
        self.patch_embed = nn.Conv2d(4, CHANNELS, 4, stride=4)
        self.block = _Block()

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        x = self.patch_embed(x)
        n, c, h, w = x.shape
        return self.block(x.flatten(2).transpose(1, 2)).transpose(1, 2).reshape(n, c, h, w)


class _Decoder(nn.Module):
    def __init__(self) -> None:
        super().__init__()
        self.up1 = nn.Conv2d(CHANNELS, CHANNELS, 3, padding=1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return nn.functional.interpolate(torch.relu(self.up1(x)), scale_factor=4.0)


class _TinyNet(nn.Module):
    """rgb (N,3,h,w), depth (N,1,h,w) -> depth (N,1,h,w) metres and a logit (N,1,h,w)."""

    def __init__(self) -> None:
        super().__init__()
        self.encoder, self.decoder = _Encoder(), _Decoder()
        self.final = nn.Conv2d(CHANNELS, 2, 1)

    def forward(self, rgb: torch.Tensor, depth: torch.Tensor
                ) -> tuple[torch.Tensor, torch.Tensor]:
        out = self.final(self.decoder(self.encoder(torch.cat([rgb, depth], dim=1))))
        return torch.relu(depth + 0.1 * out[:, :1]), out[:, 1:]


def _export(path: Path) -> Path:
    import warnings

    import onnx

    torch.manual_seed(0)
    net = _TinyNet().eval()
    rgb, depth = torch.rand(1, 3, SIZE[1], SIZE[0]), torch.rand(1, 1, SIZE[1], SIZE[0])
    with warnings.catch_warnings():  # the TorchScript exporter's deprecation notes
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(net, (rgb, depth), str(path), input_names=list(ONNX_INPUTS),
                          output_names=list(ONNX_MASK_OUTPUTS), opset_version=17,
                          dynamo=False)
    proto = onnx.load(str(path))
    onnx.helper.set_model_props(proto, onnx_metadata(
        {"name": "tiny"}, Preprocessing(size=SIZE, depth_range=(0.3, 1.5)), SIZE))
    onnx.save(proto, str(path))
    return path


def _frames(seed: int) -> list[tuple[np.ndarray, np.ndarray]]:
    rng = np.random.default_rng(seed)
    return [(rng.random((1, 3, SIZE[1], SIZE[0]), dtype=np.float32),
             (0.3 + 1.2 * rng.random((1, 1, SIZE[1], SIZE[0]))).astype(np.float32))
            for _ in range(FRAMES)]


def _run(path: Path, rgb: np.ndarray, depth: np.ndarray) -> list[np.ndarray]:
    import onnxruntime as ort

    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    return session.run(None, {"rgb": rgb, "depth": depth})


@pytest.fixture(scope="module")
def quantized(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, dict]:
    """(float export, its int8 rebuilt from the record, the record) of the tiny net."""
    pytest.importorskip("nncf")
    from tode.deploy.nncf_int8 import compute_nncf_calibration
    from tode.deploy.quantize import calibration_method, quantize_onnx

    folder = tmp_path_factory.mktemp("nncf")
    export = _export(folder / "tiny.onnx")
    calibration = folder / "tiny.int8-calibration.json"
    record = compute_nncf_calibration(export, _frames(1), calibration,
                                      prefixes=("/encoder/patch_embed/", "/final"))
    assert calibration_method(calibration) == "nncf"
    int8 = folder / "tiny-int8.onnx"
    quantize_onnx(export, int8, calibration)
    return export, int8, record


def test_nncf_quantizes_the_transformer_and_keeps_the_listed_ops_in_float(quantized) -> None:
    import onnx

    _, int8, record = quantized
    graph = onnx.load(str(int8)).graph
    producers = {o: n for n in graph.node for o in n.output}

    def dequantized(tensor: str) -> bool:
        node = producers.get(tensor)
        return node is not None and node.op_type == "DequantizeLinear"

    nodes = {n.name: n for n in graph.node}
    # the encoder's linear layers and the decoder's convolution compute in int8
    matmuls = [n for n in graph.node if n.op_type == "MatMul" and "/block/" in n.name
               and dequantized(n.input[1])]
    assert len(matmuls) >= 4  # qkv, proj, fc1, fc2 weights
    assert dequantized(nodes["/decoder/up1/Conv"].input[1])
    # SmoothQuant put its factors before the linear layers
    assert any(n.op_type == "Mul" and n.name.endswith("nncf_smooth_quant") for n in graph.node)
    # LayerNorm and Softmax read float tensors; the listed layers keep float weights
    for node in graph.node:
        if node.op_type in ("LayerNormalization", "Softmax"):
            assert not any(dequantized(i) for i in node.input), node.name
    for name in ("/encoder/patch_embed/Conv", "/final/Conv"):
        assert not dequantized(nodes[name].input[1]), name
    assert record["size"] == list(SIZE) and record["method"] == "nncf"


def test_the_int8_output_stays_close_to_float(quantized) -> None:
    export, int8, _ = quantized
    rgb, depth = _frames(2)[0]  # frames it was not calibrated on
    (depth_f, logit_f), (depth_q, logit_q) = _run(export, rgb, depth), _run(int8, rgb, depth)
    assert np.abs(depth_q - depth_f).max() < 0.05 * np.abs(depth_f).max()
    assert np.abs(logit_q - logit_f).mean() < 0.1 * (np.abs(logit_f).mean() + 1e-3)
    assert not np.array_equal(depth_q, depth_f)


def test_the_record_rebuilds_the_graph_without_nncf(quantized, monkeypatch: pytest.MonkeyPatch
                                                    ) -> None:
    import sys

    import onnx

    from tode.deploy.qdq_record import apply_record

    export, int8, record = quantized
    monkeypatch.setitem(sys.modules, "nncf", None)  # an import of nncf would fail now
    rebuilt = apply_record(onnx.load(str(export)), json.loads(json.dumps(record)))
    expected = onnx.load(str(int8))
    assert ({n.name: n.SerializeToString() for n in rebuilt.graph.node}
            == {n.name: n.SerializeToString() for n in expected.graph.node})
    # an export that lacks what the record names is refused in one line
    other = onnx.load(str(export))
    for node in other.graph.node:
        node.name = "renamed_" + node.name
    with pytest.raises(InputError, match="does not match this ONNX export"):
        apply_record(other, record)


def test_a_record_of_another_size_is_refused(quantized, tmp_path: Path) -> None:
    from tode.deploy.quantize import quantize_onnx

    export, _, record = quantized
    calibration = tmp_path / "wrong.json"
    calibration.write_text(json.dumps({**record, "size": [64, 48]}))
    with pytest.raises(InputError, match="made for the 64x48 export, this one is 32x24"):
        quantize_onnx(export, tmp_path / "out.onnx", calibration)


def test_the_int8_runners_run_the_record_beside_an_onnx_file(
        quantized, tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import shutil

    from tode.deploy.completer import DepthCompleter
    from tode.deploy.quantize import calibration_path

    export, int8, record = quantized
    monkeypatch.setenv("TODE_CACHE_DIR", str(tmp_path / "cache"))
    model = shutil.copy(export, tmp_path / "tiny.onnx")
    calibration_path(Path(model)).write_text(json.dumps(record))
    rgb, depth = _frames(3)[0]
    expected = np.concatenate(_run(int8, rgb, depth), axis=1)
    reference = _run(export, rgb, depth)[0]
    for engine in ("onnxruntime", "openvino"):
        runner = DepthCompleter.from_checkpoint(model, engine=engine, precision="int8",
                                                threads=1).runner
        assert runner.precision_ran == "int8"
        out = runner(rgb, depth)
        assert out.shape == expected.shape
        if engine == "onnxruntime":  # the same file in the same engine
            np.testing.assert_array_equal(out, expected)
        # OpenVINO's int8 kernels round differently; the depth stays close to float
        assert np.abs(out[:, :1] - reference).max() < 0.05 * np.abs(reference).max()


def test_without_nncf_calibrating_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    from tode.deploy.nncf_int8 import import_nncf

    monkeypatch.setitem(sys.modules, "nncf", None)
    with pytest.raises(InputError, match=r"^NNCF is not installed: pip install 'tode\[int8\]'"):
        import_nncf()


def test_pooled_scores_average_frames_and_pool_mask_pixels() -> None:
    values = np.zeros((3, 6))
    values[:, 0] = [0.1, 0.2, np.nan]  # rmse; the third frame has no scored pixel
    values[:, 3] = [80.0, 60.0, np.nan]  # delta 1.05
    counts = np.array([[10, 0, 10], [30, 10, 0], [0, 0, 0]])
    scores = pooled(values, np.array([True, True, False]), counts)
    assert scores.frames == 2
    assert scores.rmse == pytest.approx(0.15) and scores.delta_105 == pytest.approx(70.0)
    assert scores.mask_iou == pytest.approx(40 / 60)  # pooled pixels, not a mean of IoUs
    assert pooled(values[:1], np.array([True])).mask_iou is None


def test_the_verdict_bounds_rmse_delta_and_mask_iou() -> None:
    reference = Scores(rmse=0.100, delta_105=50.0, mask_iou=0.300, frames=81)
    close = judge(Scores(0.1009, 50.4, 0.300 - 0.9 * MASK_IOU_CHANGE, 81), reference)
    assert close.passes
    assert close.rmse_change_pct == pytest.approx(0.9)
    assert close.delta_105_change_pt == pytest.approx(0.4)
    assert close.mask_iou_change == pytest.approx(-0.009)
    assert not judge(Scores(0.1011, 50.0, 0.300, 81), reference).passes  # RMSE +1.1%
    assert not judge(Scores(0.0989, 50.0, 0.300, 81), reference).passes  # -1.1%: also moved
    assert not judge(Scores(0.100, 49.4, 0.300, 81), reference).passes  # delta -0.6 pt
    assert not judge(Scores(0.100, 50.0, 0.311, 81), reference).passes  # IoU +0.011
    no_mask = judge(Scores(0.1005, 50.0, None, 81), Scores(0.100, 50.0, None, 81))
    assert no_mask.passes and no_mask.mask_iou_change is None
