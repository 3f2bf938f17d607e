"""tode.deploy's engine registry and runners, precisions, the export an ONNX engine makes
of a checkpoint, fold_batchnorm, and the torch-free import of the deployment names (what
the low precisions do to accuracy: test_deploy_precision.py)."""

import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
import torch
from torch import nn

from tode.data.preprocess import Preprocessing
from tode.deploy import DepthCompleter
from tode.deploy.export import example_inputs, export_onnx, fold_batchnorm
from tode.deploy.onnx_format import ONNX_MASK_OUTPUTS, ONNX_OUTPUTS, read_onnx_info
from tode.deploy.runners import (
    ENGINE_REGISTRY,
    ENGINES,
    PRECISIONS,
    TorchRunner,
    check_engine,
)
from tode.errors import InputError
from tode.models import build_model, load_checkpoint, save_checkpoint

NET_W, NET_H = 64, 48
DEPTH_RANGE = (0.1, 5.0)
#: the issue's agreement bound between engines, metres
TOLERANCE_M = 1e-3
#: what bf16 may move a random network's output by, metres (8 mantissa bits)
BF16_TOLERANCE_M = 0.1


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    path = tmp_path_factory.mktemp("deploy") / "tiny.safetensors"
    save_checkpoint(build_model("tode").eval(), path,
                    Preprocessing(size=(NET_W, NET_H), depth_range=DEPTH_RANGE))
    return path


@pytest.fixture(scope="module")
def head_checkpoint(tmp_path_factory) -> Path:
    """A random TODE-Trans with the transparency head (output (N,2,H,W))."""
    torch.manual_seed(1)
    path = tmp_path_factory.mktemp("deploy-head") / "head.safetensors"
    save_checkpoint(build_model("tode", residual="filled", mask_head=True).eval(), path,
                    Preprocessing(size=(NET_W, NET_H), depth_range=DEPTH_RANGE))
    return path


def _frame(seed: int = 0, w: int = 70, h: int = 50) -> tuple[np.ndarray, np.ndarray]:
    rng = np.random.default_rng(seed)
    return (rng.integers(0, 256, (h, w, 3), dtype=np.uint8),
            rng.integers(300, 1400, (h, w)).astype(np.uint16))


def test_registry_declares_engines_and_precisions() -> None:
    assert ENGINES == ("torch", "onnxruntime", "openvino")
    assert ENGINE_REGISTRY["torch"].precisions == ("f32", "bf16", "f16")
    assert ENGINE_REGISTRY["onnxruntime"].precisions == ("f32", "int8")
    assert ENGINE_REGISTRY["openvino"].precisions == ("f32", "bf16", "f16", "int8")
    assert PRECISIONS == ("f32", "bf16", "f16", "int8")
    assert not ENGINE_REGISTRY["torch"].runs_onnx and ENGINE_REGISTRY["openvino"].runs_onnx
    assert check_engine("torch", "f16", "cuda:0").name == "torch"
    cases = [(("tensorrt",), "engine must be one of torch, onnxruntime, openvino"),
             (("onnxruntime", "bf16"), "choose from f32, int8"),
             (("openvino", "f64"), "choose from f32, bf16, f16, int8"),
             (("torch", "int8"), "choose from f32, bf16, f16"),
             (("torch", "f16", "cpu"), "needs a CUDA device")]
    for args, message in cases:
        with pytest.raises(InputError, match=message):
            check_engine(*args)


def test_bad_arguments_of_from_checkpoint_are_input_errors(checkpoint, tmp_path) -> None:
    cases = [(dict(engine="torch", onnx=tmp_path / "x.onnx"), "onnx=<file.onnx> goes with"),
             (dict(threads=0), "threads must be a whole number >= 1"),
             (dict(batch_size=0), "batch_size must be a whole number >= 1"),
             (dict(policy="keep"),
              "policy must be one of auto, auto-anchored, replace, fill-mask, fill-missing"),
             (dict(engine="torch", precision="f16"), "needs a CUDA device"),
             (dict(mode="torch-f33"), "mode must be one of torch-f32, torch-bf16"),
             (dict(mode="torch-f32", engine="torch"), "give either mode or engine"),
             (dict(engine="onnxruntime", onnx=tmp_path / "none.onnx"), "ONNX file not found")]
    for options, message in cases:
        with pytest.raises(InputError, match=message):
            DepthCompleter.from_checkpoint(checkpoint, **options)


def test_torch_runner_follows_the_interface_and_bf16_returns_float32(checkpoint) -> None:
    reference = DepthCompleter.from_checkpoint(checkpoint, mode="torch-f32")
    bf16 = DepthCompleter.from_checkpoint(checkpoint, mode="torch-bf16")
    runner = bf16.runner
    assert isinstance(runner, TorchRunner) and runner.model_config["name"] == "tode"
    assert runner.preprocessing == Preprocessing(size=(NET_W, NET_H), depth_range=DEPTH_RANGE)
    rgb, depth = example_inputs((NET_W, NET_H), batch=2)
    out = runner(rgb.numpy(), depth.numpy())
    assert out.shape == (2, 1, NET_H, NET_W) and out.dtype == np.float32
    frame = _frame(1)
    got = bf16(*frame, depth_scale=1000.0)
    assert got.dtype == np.float32
    assert got.shape == reference(*frame, depth_scale=1000.0).shape
    # what bf16 does to accuracy is checked on trained weights: test_deploy_precision.py


@pytest.mark.parametrize("engine,tolerance", [("onnxruntime", TOLERANCE_M),
                                              ("openvino", 1e-5)])
def test_onnx_engine_exports_a_checkpoint_itself(checkpoint, tmp_path, monkeypatch, engine,
                                                 tolerance) -> None:
    scratch = tmp_path / "scratch"
    scratch.mkdir()
    monkeypatch.setattr(tempfile, "tempdir", str(scratch))
    completer = DepthCompleter.from_checkpoint(checkpoint, engine=engine, threads=1)
    assert list(scratch.iterdir()) == []  # the temporary export is gone once loaded
    assert completer.size == (NET_W, NET_H) and completer.depth_range == DEPTH_RANGE
    assert completer.model_config["name"] == "tode"
    # the export records the checkpoint's preprocessing, which its runner exposes
    assert completer.runner.preprocessing == load_checkpoint(checkpoint).preprocessing
    reference = DepthCompleter.from_checkpoint(checkpoint, mode="torch-f32")
    for seed in (2, 3):
        frame = _frame(seed)
        expected = reference(*frame, depth_scale=1000.0)
        assert np.abs(completer(*frame, depth_scale=1000.0) - expected).max() < tolerance


def test_the_mask_head_runs_in_every_engine(head_checkpoint, checkpoint, tmp_path) -> None:
    import onnx

    onnx_path = tmp_path / "head.onnx"
    export_onnx(load_checkpoint(head_checkpoint), onnx_path, (NET_W, NET_H))
    assert tuple(o.name for o in onnx.load(str(onnx_path)).graph.output) == ONNX_MASK_OUTPUTS
    rgb, depth = _frame(5)
    # the network everywhere: under the head's default "auto" a mask near 0.5 could pick
    # the raw depth in one engine and the network in another
    options = dict(depth_scale=1000.0, policy="replace")
    reference = DepthCompleter.from_checkpoint(head_checkpoint, mode="torch-f32").complete(
        rgb, depth, **options)
    completers = {"torch bf16": DepthCompleter.from_checkpoint(head_checkpoint,
                                                                mode="torch-bf16")}
    for engine in ("onnxruntime", "openvino"):
        completers[engine] = DepthCompleter.from_checkpoint(head_checkpoint, engine=engine,
                                                            onnx=onnx_path, threads=1)
    tolerances = {"torch bf16": BF16_TOLERANCE_M, "onnxruntime": TOLERANCE_M,
                  "openvino": TOLERANCE_M}
    for name, completer in completers.items():
        assert completer.mask_head and completer.runner.mask_head, name
        got = completer.complete(rgb, depth, **options)
        for result in (reference, got):
            assert result.mask.shape == depth.shape and result.mask.dtype == np.float32
            assert result.mask.min() >= 0 and result.mask.max() <= 1
        diff = np.abs(got.depth - reference.depth)
        if name == "torch bf16":
            # bf16 rounds every layer; on CPUs without bf16 units the emulated rounding of a
            # random-weight network moves a few pixels by about a decimetre, so the bulk of
            # the map is what is compared there
            assert np.median(diff) < tolerances[name] / 10, name
        else:
            assert diff.max() < tolerances[name], name
        assert np.abs(got.mask - reference.mask).max() < tolerances[name], name
    # at the network size nothing is resampled: the model's own depth and sigmoid(logit)
    small_rgb, small_depth = _frame(6, NET_W, NET_H)
    with torch.no_grad():
        out = load_checkpoint(head_checkpoint)(
            torch.from_numpy(small_rgb.astype(np.float32) / 255).permute(2, 0, 1)[None],
            torch.from_numpy(small_depth.astype(np.float32) / 1000)[None, None])
    # policy replace: the network's depth itself (auto would keep the valid raw depth)
    small = DepthCompleter.from_checkpoint(head_checkpoint, mode="torch-f32").complete(
        small_rgb, small_depth, depth_scale=1000.0, policy="replace")
    np.testing.assert_allclose(small.depth, out[0, 0].clamp(*DEPTH_RANGE).numpy(), atol=1e-6)
    np.testing.assert_allclose(small.mask, torch.sigmoid(out[0, 1]).numpy(), atol=1e-6)
    no_head = DepthCompleter.from_checkpoint(checkpoint, mode="torch-f32")
    assert not no_head.mask_head and no_head.complete(rgb, depth, depth_scale=1000.0).mask is None


def test_openvino_networks_freed_in_any_order_leave_a_valid_signal_stack(checkpoint,
                                                                          tmp_path) -> None:
    """OpenVINO swaps the thread's signal stack as it makes and frees its objects; freed
    in creation order they left an unmapped one, and the next SIGCHLD killed the process
    (the whole test suite died so after the OpenVINO tests): tode.deploy.signal_stack."""
    onnx_path = tmp_path / "tiny.onnx"
    export_onnx(load_checkpoint(checkpoint), onnx_path, (NET_W, NET_H))
    done = subprocess.run([sys.executable, str(Path(__file__).with_name("signal_stack_worker.py")),
                           str(onnx_path), str(NET_W), str(NET_H)],
                          capture_output=True, text=True, timeout=300, check=False)
    assert done.returncode == 0, done.stderr[-2000:]
    assert done.stdout.split("\n")[:2] == ["stack kept: True", "survived"]


def test_onnx_outputs_must_be_ours(tmp_path) -> None:
    inputs = ("rgb", "depth")
    assert not read_onnx_info(tmp_path, inputs, ONNX_OUTPUTS, {}).mask_head
    assert read_onnx_info(tmp_path, inputs, ONNX_MASK_OUTPUTS, {}).mask_head
    with pytest.raises(InputError, match="ONNX outputs are"):
        read_onnx_info(tmp_path, inputs, ("out", "mask"), {})


def test_fold_batchnorm_removes_every_bn_after_a_conv_and_keeps_outputs() -> None:
    torch.manual_seed(0)
    model = build_model("tode").eval()
    for module in model.modules():  # non-trivial statistics, so that folding shows
        if isinstance(module, nn.BatchNorm2d):
            module.running_mean.uniform_(-0.1, 0.1)
            module.running_var.uniform_(0.5, 1.5)
    folded = fold_batchnorm(model)

    def conv_bn_pairs(net: nn.Module) -> int:
        return sum(isinstance(a, nn.Conv2d | nn.ConvTranspose2d) and isinstance(b, nn.BatchNorm2d)
                   for m in net.modules() if isinstance(m, nn.Sequential)
                   for a, b in zip(list(m), list(m)[1:], strict=False))

    assert conv_bn_pairs(model) > 0 and conv_bn_pairs(folded) == 0
    assert model is not folded and conv_bn_pairs(model) > 0  # the original is untouched
    rgb, depth = example_inputs((NET_W, NET_H), batch=2, seed=5)
    with torch.no_grad():
        assert (folded(rgb, depth) - model(rgb, depth)).abs().max() < 1e-5


def test_deployment_names_do_not_import_torch() -> None:
    code = ("import sys, tode.deploy, tode.deploy.runners, tode.deploy.policies, "
            "tode.deploy.onnx_format, tode.deploy.cli_export, tode.deploy.cli_complete; "
            "assert 'torch' not in sys.modules, 'torch imported'")
    src = str(Path(__file__).resolve().parents[1] / "src")
    run = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         env={"PYTHONPATH": src, "PATH": ""}, timeout=120)
    assert run.returncode == 0, run.stderr
