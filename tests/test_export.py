"""tode.deploy.export: ONNX and TorchScript files agree with PyTorch; the ONNX engine of
DepthCompleter and ``tode complete --engine onnxruntime``."""

import json
from pathlib import Path

import cv2
import numpy as np
import onnxruntime as ort
import pytest
import torch

from tode.cli import main as tode_main
from tode.cli_args import parse_size
from tode.data.preprocess import Preprocessing
from tode.deploy import DepthCompleter
from tode.deploy.export import example_inputs
from tode.deploy.runners import ENGINE_REGISTRY, TorchRunner
from tode.errors import InputError
from tode.models import build_model, load_checkpoint, save_checkpoint

NET_W, NET_H = 64, 48
#: the issue's agreement bound between engines, metres
TOLERANCE_M = 1e-3


@pytest.fixture(scope="module")
def exported(tmp_path_factory) -> tuple[Path, Path, Path]:
    """(checkpoint, ONNX file, TorchScript file), the files written by ``tode export``."""
    torch.manual_seed(0)
    folder = tmp_path_factory.mktemp("export")
    checkpoint = folder / "tiny.safetensors"
    save_checkpoint(build_model("tode").eval(), checkpoint,
                    Preprocessing(size=(NET_W, NET_H), depth_range=(0.1, 5.0)))
    onnx_path, ts_path = folder / "tiny.onnx", folder / "tiny.pt"
    assert tode_main(["export", "--checkpoint", str(checkpoint), "--format", "onnx",
                      "--out", str(onnx_path)]) == 0
    assert tode_main(["export", "--checkpoint", str(checkpoint), "--format", "torchscript",
                      "--out", str(ts_path)]) == 0
    return checkpoint, onnx_path, ts_path


def _reference(checkpoint: Path, rgb: torch.Tensor, depth: torch.Tensor) -> np.ndarray:
    model = load_checkpoint(checkpoint)
    with torch.no_grad():
        return model(rgb, depth).numpy()


def test_onnx_matches_pytorch_with_dynamic_batch(exported) -> None:
    checkpoint, onnx_path, _ = exported
    session = ort.InferenceSession(str(onnx_path), providers=["CPUExecutionProvider"])
    assert [i.name for i in session.get_inputs()] == ["rgb", "depth"]
    assert session.get_inputs()[0].shape == ["batch", 3, NET_H, NET_W]
    for batch in (1, 3):
        rgb, depth = example_inputs((NET_W, NET_H), batch=batch, seed=batch)
        out = session.run(None, {"rgb": rgb.numpy(), "depth": depth.numpy()})[0]
        expected = _reference(checkpoint, rgb, depth)
        assert out.shape == (batch, 1, NET_H, NET_W)
        assert np.abs(out - expected).max() < TOLERANCE_M
    meta = session.get_modelmeta().custom_metadata_map
    assert json.loads(meta["tode.model"])["name"] == "tode"
    assert json.loads(meta["tode.data"]) == {"size": [NET_W, NET_H], "depth_range": [0.1, 5.0],
                                             "rgb_resize": "area"}


def test_runners_of_an_export_expose_the_checkpoints_preprocessing(exported,
                                                                    tmp_path) -> None:
    checkpoint, _, _ = exported
    model = load_checkpoint(checkpoint)
    model.preprocessing = Preprocessing(size=(NET_W, NET_H), depth_range=(0.2, 3.0),
                                        rgb_resize="bilinear")  # no field at its default
    trained = tmp_path / "bilinear.safetensors"
    save_checkpoint(model, trained)
    recorded = load_checkpoint(trained).preprocessing
    assert recorded == model.preprocessing
    onnx_path, ts_path = tmp_path / "bilinear.onnx", tmp_path / "bilinear.pt"
    for fmt, out in (("onnx", onnx_path), ("torchscript", ts_path)):
        assert tode_main(["export", "--checkpoint", str(trained), "--format", fmt,
                          "--out", str(out)]) == 0
    for engine in ("onnxruntime", "openvino"):
        assert ENGINE_REGISTRY[engine].open_onnx(onnx_path, threads=1).preprocessing == recorded
    assert TorchRunner(load_checkpoint(trained)).preprocessing == recorded
    extra = {"tode.json": ""}
    torch.jit.load(str(ts_path), _extra_files=extra)
    assert json.loads(json.loads(extra["tode.json"])["tode.data"]) == recorded.to_dict()
    completer = DepthCompleter.from_checkpoint(onnx_path, engine="onnxruntime")
    assert completer.preprocessing == recorded == completer.runner.preprocessing


def test_torchscript_matches_pytorch(exported) -> None:
    checkpoint, _, ts_path = exported
    module = torch.jit.load(str(ts_path))
    rgb, depth = example_inputs((NET_W, NET_H), batch=2, seed=7)
    with torch.no_grad(), torch.jit.optimized_execution(False):  # skip the JIT's profiling runs
        out = module(rgb, depth).numpy()
    assert np.abs(out - _reference(checkpoint, rgb, depth)).max() < TOLERANCE_M


def test_onnx_engine_of_the_completer(exported, tmp_path, capsys) -> None:
    checkpoint, onnx_path, _ = exported
    rng = np.random.default_rng(0)
    rgb = rng.integers(0, 256, (61, 83, 3), dtype=np.uint8)
    depth = rng.integers(300, 1400, (61, 83)).astype(np.uint16)
    torch_out = DepthCompleter.from_checkpoint(checkpoint, mode="torch-f32")(
        rgb, depth, depth_scale=1000.0)
    from_onnx = DepthCompleter.from_checkpoint(onnx_path, engine="onnxruntime")
    assert from_onnx.size == (NET_W, NET_H) and from_onnx.depth_range == (0.1, 5.0)
    assert np.abs(from_onnx(rgb, depth, depth_scale=1000.0) - torch_out).max() < TOLERANCE_M
    with pytest.raises(InputError, match="engine must be one of torch, onnxruntime, openvino"):
        DepthCompleter.from_checkpoint(checkpoint, engine=str(onnx_path))  # no path-as-engine
    by_name = DepthCompleter.from_checkpoint(checkpoint, engine="onnxruntime", onnx=onnx_path)
    assert np.abs(by_name(rgb, depth, depth_scale=1000.0) - torch_out).max() < TOLERANCE_M

    import cv2

    cv2.imwrite(str(tmp_path / "f_Color.png"), rgb[..., ::-1])
    cv2.imwrite(str(tmp_path / "f_Depth.png"), depth)
    out = tmp_path / "out"
    code = tode_main(["complete", "--checkpoint", str(onnx_path), "--engine", "onnxruntime",
                      "--rgb", str(tmp_path / "f_Color.png"), "--depth",
                      str(tmp_path / "f_Depth.png"), "--out", str(out), "--npy", "--no-viz"])
    assert code == 0, capsys.readouterr().err
    assert np.abs(np.load(out / "f_depth.npy") - torch_out).max() < TOLERANCE_M


def test_openvino_engine_of_the_completer(exported, tmp_path, capsys) -> None:
    checkpoint, onnx_path, _ = exported
    rng = np.random.default_rng(1)
    frames = [(rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
               rng.integers(300, 1400, (h, w)).astype(np.uint16)) for h, w in ((61, 83), (48, 64))]
    reference = DepthCompleter.from_checkpoint(checkpoint, mode="torch-f32")
    completer = DepthCompleter.from_checkpoint(onnx_path, engine="openvino", threads=1)
    assert completer.size == (NET_W, NET_H) and completer.depth_range == (0.1, 5.0)
    for rgb, depth in frames:
        expected = reference(rgb, depth, depth_scale=1000.0)
        assert np.abs(completer(rgb, depth, depth_scale=1000.0) - expected).max() < 1e-5
    batch = completer.complete_batch([rgb for rgb, _ in frames], [d for _, d in frames],
                                     depth_scale=1000.0)  # batch of 2: another compiled shape
    for (rgb, depth), result in zip(frames, batch, strict=True):
        expected = reference(rgb, depth, depth_scale=1000.0)
        assert np.abs(result.depth - expected).max() < 1e-5
    with pytest.raises(InputError, match="precision 'bf16' is not supported by the "
                       "onnxruntime engine"):
        DepthCompleter.from_checkpoint(checkpoint, engine="onnxruntime", precision="bf16")
    rgb, depth = frames[0]
    cv2.imwrite(str(tmp_path / "f_Color.png"), rgb[..., ::-1])
    cv2.imwrite(str(tmp_path / "f_Depth.png"), depth)
    out = tmp_path / "out"
    code = tode_main(["complete", "--checkpoint", str(checkpoint), "--engine", "openvino",
                      "--onnx", str(onnx_path), "--rgb", str(tmp_path / "f_Color.png"),
                      "--depth", str(tmp_path / "f_Depth.png"), "--out", str(out), "--npy",
                      "--no-viz"])
    assert code == 0, capsys.readouterr().err
    expected = reference(rgb, depth, depth_scale=1000.0)
    assert np.abs(np.load(out / "f_depth.npy") - expected).max() < 1e-5
    code = tode_main(["complete", "--checkpoint", str(checkpoint), "--engine", "torch",
                      "--precision", "f16",
                      "--rgb", str(tmp_path / "f_Color.png"), "--depth",
                      str(tmp_path / "f_Depth.png"), "--out", str(tmp_path / "o2")])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and "needs a CUDA device" in err[0]
    assert not (tmp_path / "o2").exists()


def test_export_bad_usage(exported, tmp_path, capsys) -> None:
    checkpoint, _, _ = exported
    assert parse_size("320x240") == (320, 240)
    cases = [(["--out", str(tmp_path)], "is a folder"),
             (["--size", "64by48", "--out", str(tmp_path / "m.onnx")], "size"),
             (["--size", "16x16", "--out", str(tmp_path / "m.onnx")], "minimum")]
    for args, needle in cases:
        code = tode_main(["export", "--checkpoint", str(checkpoint), "--format", "onnx", *args])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and needle in err[0], (args, err)
    assert not (tmp_path / "m.onnx").exists()
    code = tode_main(["export", "--checkpoint", str(tmp_path / "none.safetensors"), "--format",
                      "onnx", "--out", str(tmp_path / "m.onnx")])
    assert code == 2


def test_filled_residual_network_exports_to_onnx(tmp_path: Path) -> None:
    """The hole filling inside ``residual="filled"`` (pooling pyramid) survives the export."""
    from tode.deploy.export import export_onnx

    torch.manual_seed(0)
    model = build_model("tode", residual="filled").eval()
    path = tmp_path / "filled.onnx"
    export_onnx(model, path, (NET_W, NET_H))
    rgb, depth = example_inputs((NET_W, NET_H), batch=2, seed=3)
    with torch.no_grad():
        expected = model(rgb, depth).numpy()
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    out = session.run(None, {"rgb": rgb.numpy(), "depth": depth.numpy()})[0]
    assert np.abs(out - expected).max() < TOLERANCE_M


def test_a_network_with_its_heads_at_half_size_exports_to_onnx(tmp_path: Path) -> None:
    """``head_stride=2`` (its pooling and upsampling) survives the export: the ONNX file
    agrees with PyTorch at batch 1 and 2 (the batch is the export's dynamic axis)."""
    from tode.deploy.export import export_onnx

    torch.manual_seed(0)
    model = build_model("tode", residual="filled", mask_head=True,
                        mask_head_inputs="pyramid+input", head_stride=2, embed_dim=12,
                        num_heads=[3, 6, 12, 24], decoder_channels=[32, 32, 16, 16],
                        head_channels=16, mask_head_channels=8).eval()
    path = tmp_path / "half.onnx"
    export_onnx(model, path, (NET_W, NET_H))
    session = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    for batch in (1, 2):
        rgb, depth = example_inputs((NET_W, NET_H), batch=batch, seed=5)
        with torch.no_grad():
            expected = model(rgb, depth).numpy()
        out = session.run(None, {"rgb": rgb.numpy(), "depth": depth.numpy()})
        assert np.abs(out[0] - expected[:, :1]).max() < TOLERANCE_M
        assert np.abs(out[1] - expected[:, 1:]).max() < 1e-3
