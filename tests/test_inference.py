"""tode.deploy (DepthCompleter) and ``tode complete``."""

import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

import tode
from tode.cli import main as tode_main
from tode.data.preprocess import Preprocessing
from tode.deploy import DepthCompleter
from tode.deploy import completer as completer_module
from tode.deploy.completer import DEFAULT_BATCH_SIZE
from tode.deploy.modes import default_choice
from tode.deploy.outputs import MANIFEST_NAME
from tode.deploy.policies import auto_weight
from tode.errors import InputError
from tode.geometry import read_ply
from tode.models import build_model, save_checkpoint

NET_W, NET_H = 64, 48
DEPTH_RANGE = (0.1, 5.0)


@pytest.fixture(scope="module")
def checkpoint(tmp_path_factory) -> Path:
    torch.manual_seed(0)
    model = build_model("tode").eval()
    path = tmp_path_factory.mktemp("ckpt") / "tiny.safetensors"
    save_checkpoint(model, path, Preprocessing(size=(NET_W, NET_H), depth_range=DEPTH_RANGE))
    return path


@pytest.fixture(scope="module")
def head_checkpoint(tmp_path_factory) -> Path:
    """A random TODE-Trans with the transparency head, its logit's bias set so that about
    half of a random frame's pixels are predicted transparent."""
    torch.manual_seed(0)
    model = build_model("tode", residual="filled", mask_head=True).eval()
    rgb, depth_mm = _frame(NET_W, NET_H, seed=20)
    with torch.no_grad():
        logit = model(torch.from_numpy(rgb.astype(np.float32) / 255).permute(2, 0, 1)[None],
                      torch.from_numpy(depth_mm.astype(np.float32) / 1000)[None, None])[0, 1]
        model.mask_final[3].bias -= logit.median()
    path = tmp_path_factory.mktemp("ckpt-head") / "head.safetensors"
    save_checkpoint(model, path, Preprocessing(size=(NET_W, NET_H), depth_range=DEPTH_RANGE))
    return path


@pytest.fixture(scope="module")
def completer(checkpoint) -> DepthCompleter:
    return DepthCompleter.from_checkpoint(checkpoint, mode="torch-f32")


def _frame(w: int, h: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """(H,W,3) uint8 colour and (H,W) uint16 millimetre depth with a hole."""
    rng = np.random.default_rng(seed)
    rgb = rng.integers(0, 256, (h, w, 3), dtype=np.uint8)
    depth = rng.integers(400, 1500, (h, w)).astype(np.uint16)
    depth[h // 4: h // 2, w // 4: w // 2] = 0
    return rgb, depth


def test_settings_come_from_the_checkpoint(completer) -> None:
    assert completer.size == (NET_W, NET_H)
    assert completer.depth_range == DEPTH_RANGE
    assert completer.policy == "replace"
    assert completer.model_config["name"] == "tode"


def test_network_size_output_equals_the_model(completer, checkpoint) -> None:
    rgb, depth_mm = _frame(NET_W, NET_H)
    out = completer(rgb, depth_mm, depth_scale=1000.0)
    model = build_model("tode")
    from safetensors.torch import load_file

    model.load_state_dict(load_file(str(checkpoint)))
    model.eval()
    rgb_t = torch.from_numpy(rgb.astype(np.float32) / 255).permute(2, 0, 1)[None]
    depth_t = torch.from_numpy(depth_mm.astype(np.float32) / 1000)[None, None]
    with torch.no_grad():
        expected = model(rgb_t, depth_t)[0, 0].clamp(*DEPTH_RANGE).numpy()
    assert out.shape == (NET_H, NET_W) and out.dtype == np.float32
    np.testing.assert_allclose(out, expected, atol=1e-5)


@pytest.mark.parametrize("size", [(37, 53), (131, 97)])
def test_any_size_gives_input_size_output(completer, size) -> None:
    rgb, depth_mm = _frame(*size, seed=2)
    out = completer(rgb, depth_mm, depth_scale=1000.0)
    assert out.shape == (size[1], size[0]) and out.dtype == np.float32
    assert out.min() >= DEPTH_RANGE[0] and out.max() <= DEPTH_RANGE[1]


def test_resize_to_network_size_is_exact_for_an_integer_factor(completer) -> None:
    # A 2x2-replicated frame shrinks back to the original exactly (area for colour,
    # nearest for depth), so the network sees the same input.
    rgb, depth_mm = _frame(NET_W, NET_H, seed=3)
    big_rgb = np.repeat(np.repeat(rgb, 2, axis=0), 2, axis=1)
    big_depth = np.repeat(np.repeat(depth_mm, 2, axis=0), 2, axis=1)
    small = completer.complete(rgb, depth_mm, depth_scale=1000.0)
    big = completer.complete(big_rgb, big_depth, depth_scale=1000.0)
    np.testing.assert_allclose(big.network_depth, small.network_depth, atol=1e-5)
    assert big.depth.shape == (2 * NET_H, 2 * NET_W)


def test_uint16_with_scale_equals_float_metres(completer) -> None:
    rgb, depth_mm = _frame(50, 40, seed=4)
    metres = depth_mm.astype(np.float32) / np.float32(1000.0)
    np.testing.assert_array_equal(completer(rgb, depth_mm, depth_scale=1000.0),
                                  completer(rgb, metres))
    quarter_mm = (depth_mm.astype(np.uint32) * 4).astype(np.uint16)  # L515-style 4000/m
    np.testing.assert_allclose(completer(rgb, quarter_mm, depth_scale=4000.0),
                               completer(rgb, metres), atol=1e-6)


def test_depth_outside_the_range_is_missing(completer) -> None:
    rgb, depth_mm = _frame(NET_W, NET_H, seed=5)
    far = depth_mm.copy()
    far[:5, :5] = 9000  # 9 m, beyond the 5 m range
    zeroed = depth_mm.copy()
    zeroed[:5, :5] = 0
    np.testing.assert_array_equal(completer(rgb, far, depth_scale=1000.0),
                                  completer(rgb, zeroed, depth_scale=1000.0))


def test_policies(completer) -> None:
    rgb, depth_mm = _frame(45, 35, seed=6)
    raw = depth_mm.astype(np.float32) / np.float32(1000.0)
    mask = np.zeros(raw.shape, bool)
    mask[5:20, 10:30] = True
    replaced = completer(rgb, raw)
    in_mask = completer(rgb, raw, mask=mask, policy="fill-mask")
    np.testing.assert_array_equal(in_mask[~mask], raw[~mask])  # raw kept exactly, holes too
    np.testing.assert_array_equal(in_mask[mask], replaced[mask])
    missing = completer(rgb, raw, policy="fill-missing")
    hole = raw == 0
    np.testing.assert_array_equal(missing[~hole], raw[~hole])
    np.testing.assert_array_equal(missing[hole], replaced[hole])
    with pytest.raises(InputError, match="needs a mask"):
        completer(rgb, raw, policy="fill-mask")
    with pytest.raises(ValueError, match="policy"):
        completer(rgb, raw, policy="keep")


def test_auto_is_the_default_of_a_mask_head_and_keeps_the_raw_depth_exactly(
        head_checkpoint) -> None:
    completer = DepthCompleter.from_checkpoint(head_checkpoint, mode="torch-f32")
    assert completer.mask_head and completer.policy == "auto"
    rgb, depth_mm = _frame(90, 70, seed=21)
    depth_mm[:6, -6:] = 7000  # beyond the 5 m range
    auto = completer.complete(rgb, depth_mm, depth_scale=1000.0)
    replaced = completer(rgb, depth_mm, depth_scale=1000.0, policy="replace")
    raw = depth_mm.astype(np.float32) / np.float32(1000.0)  # what the reader decodes
    weight = auto_weight(auto.mask)
    valid = depth_mm > 0  # the readings beyond the model's 5 m range are valid too
    beyond = depth_mm > 5000
    keep = (weight == 0) & valid
    network = ((weight == 1) & ~beyond) | ~valid
    assert keep.sum() > 100 and (network & valid).sum() > 100 and (keep & beyond).any()
    assert np.array_equal(auto.depth[keep].view(np.uint32), raw[keep].view(np.uint32))
    assert np.array_equal(auto.depth[network], replaced[network])
    assert (~valid).sum() > 100 and np.array_equal(auto.depth[~valid], replaced[~valid])
    # a reading beyond the range is never blended: the network's or the raw depth's
    assert np.isin(auto.weight[beyond], (0, 1)).all()
    np.testing.assert_allclose(auto.weight[valid & ~beyond], weight[valid & ~beyond])


def test_auto_needs_a_mask_head(completer, checkpoint, tmp_path, capsys) -> None:
    rgb, depth_mm = _frame(40, 30, seed=22)
    with pytest.raises(InputError, match="policy 'auto' needs a network with a mask head"):
        completer(rgb, depth_mm, depth_scale=1000.0, policy="auto")
    with pytest.raises(InputError, match="policy 'auto' needs a network with a mask head"):
        DepthCompleter.from_checkpoint(checkpoint, policy="auto")
    rgb_path, depth_path, _, _ = _write_pair(tmp_path, "a")
    code, err = _complete(["--checkpoint", str(checkpoint), "--rgb", str(rgb_path),
                           "--depth", str(depth_path), "--policy", "auto", "--out",
                           str(tmp_path / "o")], capsys)
    lines = err.strip().splitlines()
    assert code == 2 and len(lines) == 1 and "needs a network with a mask head" in lines[0]
    assert not (tmp_path / "o").exists()


def test_intrinsics_are_scaled_to_the_network_size(completer) -> None:
    rgb, depth_mm = _frame(128, 72, seed=7)
    K = np.array([[100.0, 0, 63.5], [0, 90.0, 35.5], [0, 0, 1]])
    result = completer.complete(rgb, depth_mm, K=K, depth_scale=1000.0)
    sx, sy = NET_W / 128, NET_H / 72
    expected = np.array([[100.0 * sx, 0, 63.5 * sx], [0, 90.0 * sy, 35.5 * sy], [0, 0, 1]])
    np.testing.assert_allclose(result.K_net, expected)
    np.testing.assert_array_equal(result.K, K)
    with pytest.raises(InputError, match="intrinsics"):
        completer.complete(rgb, depth_mm, K=np.eye(2), depth_scale=1000.0)


def test_batch_equals_single_frames(completer) -> None:
    frames = [_frame(64, 48, 8), _frame(33, 70, 9), _frame(90, 60, 10)]
    batch = completer.complete_batch([f[0] for f in frames], [f[1] for f in frames],
                                     depth_scale=1000.0, batch_size=2)
    assert len(batch) == 3
    for (rgb, depth), result in zip(frames, batch, strict=True):
        np.testing.assert_allclose(result.depth, completer(rgb, depth, depth_scale=1000.0),
                                   atol=1e-5)


def _count_calls(monkeypatch, module, name: str) -> list:
    """Replace ``module.name`` with a wrapper that records each call's first argument."""
    calls: list = []
    real = getattr(module, name)

    def counted(*args, **kwargs):
        calls.append(args[0] if args else None)
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, counted)
    return calls


def test_the_policy_is_checked_once_a_call(completer, monkeypatch) -> None:
    frames = [_frame(40, 30, seed) for seed in (30, 31, 32)]
    rgbs, depths = [f[0] for f in frames], [f[1] for f in frames]
    checks = _count_calls(monkeypatch, completer_module, "check_policy")
    completer.complete_batch(rgbs, depths, depth_scale=1000.0, policy="fill-missing")
    assert checks == ["fill-missing"]
    completer.complete_batch(rgbs, depths, depth_scale=1000.0)  # the completer's own: checked
    assert checks == ["fill-missing"]                          # when it was built
    with pytest.raises(InputError, match="policy 'fill-mask' needs a mask"):
        completer.complete_batch(rgbs, depths, depth_scale=1000.0, policy="fill-mask")


def test_complete_prepared_takes_a_frame_only_when_its_batch_runs(completer) -> None:
    frames = [_frame(40, 30, seed) for seed in (33, 34, 35)]
    taken: list[int] = []

    def prepared():
        for i, (rgb, depth) in enumerate(frames):
            taken.append(i)
            yield completer.prepare(rgb, depth, depth_scale=1000.0)

    stream = completer.complete_prepared(prepared(), batch_size=2)
    first = next(stream)
    assert taken == [0, 1]  # one batch of two, the third frame not read yet
    rest = list(stream)
    assert taken == [0, 1, 2] and len(rest) == 2
    for (rgb, depth), result in zip(frames, [first, *rest], strict=True):
        # a batch of two rounds a float32 ulp apart from one frame at a time
        np.testing.assert_allclose(result.depth, completer(rgb, depth, depth_scale=1000.0),
                                   atol=1e-5)


def test_one_batch_size_default_for_the_library_and_the_commands(checkpoint) -> None:
    from tode.deploy.cli_complete import build_parser
    from tode.deploy.model_options import load_completer
    from tode.robots.cli_live import build_parser as live_parser

    assert DepthCompleter.from_checkpoint(checkpoint).batch_size == DEFAULT_BATCH_SIZE
    args = build_parser().parse_args(["--rgb", "a.png", "--depth", "b.png", "--out", "o"])
    assert args.batch_size == DEFAULT_BATCH_SIZE
    live = live_parser().parse_args(["--checkpoint", str(checkpoint), "--engine", "torch"])
    assert load_completer(live, "tode live").batch_size == DEFAULT_BATCH_SIZE


def test_the_api_runs_the_commands_default_mode_and_exact_f32_when_asked(checkpoint, capsys
                                                                        ) -> None:
    from tode.deploy.cli_complete import build_parser
    from tode.deploy.model_options import load_completer
    from tode.deploy.modes import EXACT_MODE
    from tode.deploy.runners import TorchRunner

    args = build_parser().parse_args(["--checkpoint", str(checkpoint), "--rgb", "a.png",
                                       "--depth", "b.png", "--out", "o"])
    command = load_completer(args, "tode complete")
    line = capsys.readouterr().err.strip()
    api = DepthCompleter.from_checkpoint(checkpoint)
    here = default_choice(checkpoint=Path(checkpoint))
    assert api.mode == command.mode == here.mode.name
    assert api.mode_description.startswith(f"mode {here.mode.name} (default: {here.reason}")
    assert line == f"tode complete: {api.mode_description}"  # the line the command prints
    assert type(api.runner) is type(command.runner)
    exact = DepthCompleter.from_checkpoint(checkpoint, mode=EXACT_MODE.name)
    assert exact.mode == "torch-f32" and isinstance(exact.runner, TorchRunner)
    assert exact.runner.precision_ran == "f32"
    assert exact.mode_description == "mode torch-f32 (as asked; computes in f32)"
    rgb, depth_mm = _frame(NET_W, NET_H, seed=12)
    with torch.no_grad():
        model = exact.runner.model
        out = model(torch.from_numpy(rgb.astype(np.float32) / 255).permute(2, 0, 1)[None],
                    torch.from_numpy(depth_mm.astype(np.float32) / 1000)[None, None])
    np.testing.assert_allclose(exact(rgb, depth_mm, depth_scale=1000.0, policy="replace"),
                               out[0, 0].clamp(*DEPTH_RANGE).numpy(), rtol=0, atol=1e-6)


def test_bad_inputs_raise_input_error(completer) -> None:
    rgb, depth_mm = _frame(40, 40, seed=11)
    metres = depth_mm.astype(np.float32) / 1000
    nan = metres.copy()
    nan[0, 0] = np.nan
    cases = [
        (dict(rgb=rgb, depth=depth_mm), "depth scale"),
        (dict(rgb=rgb, depth=nan), "NaN"),
        (dict(rgb=rgb, depth=np.zeros_like(metres)), "no valid value"),
        (dict(rgb=rgb[:30], depth=metres), "colour is 40x30 but depth is 40x40"),
        (dict(rgb=rgb.astype(np.float32), depth=metres), "uint8"),
        (dict(rgb=rgb, depth=metres, mask=np.ones((3, 3), bool)),
         "mask is 3x3 but depth is 40x40 pixels"),
        (dict(rgb=rgb, depth=metres, K=[[40.0, 0, 1e308], [0, 40.0, 20], [0, 0, 1]]),
         "beyond any camera's"),
    ]
    for kwargs, message in cases:
        with pytest.raises(InputError, match=message):
            completer(**kwargs)
    zero_nan = metres.copy()
    zero_nan[0, 0] = 0
    np.testing.assert_array_equal(completer(rgb, nan, nonfinite="missing"),
                                  completer(rgb, zero_nan))


# --- the command line -------------------------------------------------------------------

def _write_pair(folder: Path, stem: str, w: int = 57, h: int = 43, seed: int = 0
                ) -> tuple[Path, Path, np.ndarray, np.ndarray]:
    rgb, depth_mm = _frame(w, h, seed)
    folder.mkdir(parents=True, exist_ok=True)
    rgb_path, depth_path = folder / f"{stem}_Color.png", folder / f"{stem}_Depth.png"
    cv2.imwrite(str(rgb_path), rgb[..., ::-1])
    cv2.imwrite(str(depth_path), depth_mm)
    return rgb_path, depth_path, rgb, depth_mm


def _intrinsics(path: Path, w: int = 57, h: int = 43) -> np.ndarray:
    path.write_text(json.dumps({"fx": 50.0, "fy": 55.0, "ppx": 28.0, "ppy": 21.0,
                                "width": w, "height": h}))
    return np.array([[50.0, 0, 28.0], [0, 55.0, 21.0], [0, 0, 1]])


def _complete(args: list[str], capsys) -> tuple[int, str]:
    code = tode_main(["complete", *args])
    return code, capsys.readouterr().err


def test_cli_single_pair_outputs(tmp_path, checkpoint, capsys) -> None:
    rgb_path, depth_path, rgb, depth_mm = _write_pair(tmp_path / "in", "cap")
    K = _intrinsics(tmp_path / "in" / "K.json")
    out = tmp_path / "out"
    code, err = _complete(["--checkpoint", str(checkpoint), "--rgb", str(rgb_path), "--depth",
                           str(depth_path), "--intrinsics", str(tmp_path / "in" / "K.json"),
                           "--out", str(out), "--npy", "--exr"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == [
        "cap.ply", "cap_depth.exr", "cap_depth.npy", "cap_depth.png", "cap_viz.png",
        MANIFEST_NAME]
    # the command's default mode is the API's
    default = DepthCompleter.from_checkpoint(checkpoint)
    assert default.mode == default_choice(checkpoint=Path(checkpoint)).mode.name
    expected = default(rgb, depth_mm, depth_scale=1000.0)
    np.testing.assert_array_equal(np.load(out / "cap_depth.npy"), expected)
    png = cv2.imread(str(out / "cap_depth.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint16
    np.testing.assert_array_equal(png, np.round(expected * 1000).astype(np.uint16))
    from tode.data.io import read_exr_depth

    np.testing.assert_array_equal(read_exr_depth(out / "cap_depth.exr"), expected)
    points, colors = read_ply(out / "cap.ply")
    valid = expected > 0
    assert len(points) == int(valid.sum())
    v, u = np.nonzero(valid)
    z = expected[valid]
    np.testing.assert_allclose(points[:, 0], (u - K[0, 2]) * z / K[0, 0], atol=1e-5)
    np.testing.assert_allclose(points[:, 1], (v - K[1, 2]) * z / K[1, 1], atol=1e-5)
    np.testing.assert_allclose(points[:, 2], z, atol=1e-6)
    np.testing.assert_array_equal(colors, rgb[valid])
    viz = cv2.imread(str(out / "cap_viz.png"))
    assert viz.shape[1] >= 4 * 57 and viz.shape[0] > 43


def test_cli_writes_the_mask_of_a_mask_head_model(tmp_path, head_checkpoint, capsys) -> None:
    rgb_path, depth_path, rgb, depth_mm = _write_pair(tmp_path / "in", "cap")
    out = tmp_path / "out"
    code, err = _complete(["--checkpoint", str(head_checkpoint), "--engine", "torch", "--rgb",
                           str(rgb_path), "--depth", str(depth_path), "--out", str(out)],
                          capsys)
    assert code == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["cap_depth.png", "cap_mask.png",
                                                     "cap_viz.png", MANIFEST_NAME]
    expected = DepthCompleter.from_checkpoint(head_checkpoint, mode="torch-f32").complete(
        rgb, depth_mm, depth_scale=1000.0)
    png = cv2.imread(str(out / "cap_mask.png"), cv2.IMREAD_UNCHANGED)
    assert png.dtype == np.uint8 and png.shape == depth_mm.shape
    np.testing.assert_array_equal(png, np.round(expected.mask * 255).astype(np.uint8))
    assert 0 < png.min() < 128 < png.max() < 255  # both sides of the threshold
    depth = cv2.imread(str(out / "cap_depth.png"), cv2.IMREAD_UNCHANGED)
    np.testing.assert_array_equal(depth, np.round(expected.depth * 1000).astype(np.uint16))
    viz = cv2.imread(str(out / "cap_viz.png"))
    assert viz.shape[1] >= 5 * 57  # RGB, raw, completed, change and the mask tile


def test_write_outputs_removes_the_visualisation_of_a_failed_frame(tmp_path) -> None:
    """The visualisation is written in a second thread: when another output of the frame
    fails, the frame leaves no file, the visualisation included."""
    from tode.deploy.files import output_paths, write_outputs

    rgb, depth_mm = _frame(32, 24)
    depth = depth_mm.astype(np.float32) / 1000

    class Broken:
        def __init__(self) -> None:
            self.depth, self.raw, self.mask = depth, depth, None
            self.raw_valid, self.weight, self.auto_weight = depth > 0, None, None

        def pointcloud(self, rgb: np.ndarray):
            raise OSError("disk full")

    paths = output_paths(tmp_path, "cap", False, False, True, True)
    with pytest.raises(OSError, match="disk full"):
        write_outputs(paths, rgb, 1000.0, Broken())
    assert list(tmp_path.iterdir()) == []


def _plain_completion(w: int, h: int) -> tuple[np.ndarray, object]:
    """A w x h frame's RGB and a completion without a mask that changed nothing (the raw
    depth returned), for drawing its picture."""
    rgb, depth_mm = _frame(w, h)
    depth = depth_mm.astype(np.float32) / 1000

    class Plain:
        def __init__(self) -> None:
            self.depth, self.raw, self.mask = depth, depth, None
            self.raw_valid, self.weight, self.auto_weight = depth > 0, None, None

    return rgb, Plain()


def test_visualisation_shrinks_the_tiles_of_a_large_capture() -> None:
    """A capture taller than VIZ_MAX_TILE_HEIGHT is drawn with tiles shrunk by an integer
    factor, each the 2x2 mean of the capture's pixels (the RGB tile)."""
    from tode.deploy.files import VIZ_MAX_TILE_HEIGHT, visualisation
    from tode.viz import TILE_GAP_PX

    h, w = VIZ_MAX_TILE_HEIGHT + 20, 60  # just over the cap: shrunk by 2
    rgb, completion = _plain_completion(w, h)
    panel = visualisation(rgb, completion)
    th, tw = h // 2, w // 2
    assert panel.shape[1] == 4 * tw + 3 * TILE_GAP_PX
    mean = rgb.reshape(th, 2, tw, 2, 3).astype(np.float64).mean(axis=(1, 3))
    offsets = [y for y in range(panel.shape[0] - th)
               if np.abs(panel[y:y + th, :tw].astype(np.float64) - mean).max() <= 1]
    assert len(offsets) == 1  # the RGB tile, below its title


@pytest.mark.parametrize(("h", "expected"), [(480, 240), (720, 240), (360, 360), (200, 400)])
def test_visualisation_under_the_stream_cap_shrinks_to_it_but_not_below_the_least_height(
        h: int, expected: int) -> None:
    """Under VIZ_STREAM_TILE_HEIGHT (240 rows) 480- and 720-row captures are drawn at 240
    rows (factors 2 and 3); a 360-row one keeps its size (a factor 2 would take it under
    VIZ_MIN_TILE_HEIGHT); a 200-row one is enlarged by 2, as under the default cap. The
    tiles' width tells their size: the panel is four tiles and three gaps wide."""
    from tode.deploy.files import VIZ_MIN_TILE_HEIGHT, VIZ_STREAM_TILE_HEIGHT, visualisation
    from tode.viz import TILE_GAP_PX

    assert VIZ_STREAM_TILE_HEIGHT == VIZ_MIN_TILE_HEIGHT == 240
    w = h // 3 * 2
    rgb, completion = _plain_completion(w, h)
    panel = visualisation(rgb, completion, VIZ_STREAM_TILE_HEIGHT)
    tw = w * expected // h
    assert panel.shape[1] == 4 * tw + 3 * TILE_GAP_PX


def test_cli_without_intrinsics_writes_no_point_cloud(tmp_path, checkpoint, capsys) -> None:
    rgb_path, depth_path, _, _ = _write_pair(tmp_path, "x")
    code, err = _complete(["--checkpoint", str(checkpoint), "--rgb", str(rgb_path), "--depth",
                           str(depth_path), "--out", str(tmp_path / "o"), "--no-viz"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == sorted(["x_depth.png",
                                                                         MANIFEST_NAME])


def test_cli_folder_modes(tmp_path, checkpoint, capsys) -> None:
    root = tmp_path / "rs"
    for i in range(2):
        _write_pair(root, f"frame{i}", seed=i)
    _intrinsics(root / "intrinsics.json")
    code, err = _complete(["--checkpoint", str(checkpoint), "--folder", str(root), "--out",
                           str(tmp_path / "o1"), "--batch-size", "2"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "o1").iterdir()) == [
        "frame0.ply", "frame0_depth.png", "frame0_viz.png",
        "frame1.ply", "frame1_depth.png", "frame1_viz.png", MANIFEST_NAME]
    layout = tmp_path / "layout"
    (layout / "color").mkdir(parents=True)
    (layout / "depth").mkdir()
    rgb, depth_mm = _frame(40, 32, 3)
    cv2.imwrite(str(layout / "color" / "000001.png"), rgb)
    cv2.imwrite(str(layout / "depth" / "000001.png"), depth_mm)
    code, err = _complete(["--checkpoint", str(checkpoint), "--folder", str(layout), "--out",
                           str(tmp_path / "o2"), "--no-viz"], capsys)
    assert code == 0, err
    assert sorted(p.name for p in (tmp_path / "o2").iterdir()) == ["000001_depth.png",
                                                                   MANIFEST_NAME]


def _bad_cases(tmp: Path) -> list[tuple[list[str], str]]:
    """(arguments after --checkpoint, text the one-line error must hold)."""
    rgb_path, depth_path, _, depth_mm = _write_pair(tmp / "ok", "ok")
    garbage = tmp / "garbage.png"
    garbage.write_bytes(b"not a png at all")
    small_depth = tmp / "small_Depth.png"
    cv2.imwrite(str(small_depth), depth_mm[:20, :20])
    depth8 = tmp / "d8.png"
    cv2.imwrite(str(depth8), (depth_mm // 10).astype(np.uint8))
    nan = tmp / "nan.npy"
    metres = depth_mm.astype(np.float32) / 1000
    metres[3, 3] = np.inf
    np.save(nan, metres)
    small_mask = tmp / "small_mask.png"
    cv2.imwrite(str(small_mask), np.ones((20, 20), np.uint8))
    zero = tmp / "zero.png"
    cv2.imwrite(str(zero), np.zeros_like(depth_mm))
    bad_k = tmp / "bad.json"
    bad_k.write_text("{fx: 1,")
    a_file = tmp / "plainfile"
    a_file.write_text("x")
    pair = ["--rgb", str(rgb_path), "--depth", str(depth_path)]
    return [
        (["--rgb", str(tmp / "nope.png"), "--depth", str(depth_path)], "nope.png"),
        (["--rgb", str(garbage), "--depth", str(depth_path)], "garbage.png"),
        (["--rgb", str(rgb_path), "--depth", str(small_depth)], "small_Depth.png"),
        (["--rgb", str(rgb_path), "--depth", str(depth8)], "8-bit"),
        (["--rgb", str(rgb_path), "--depth", str(nan)], "NaN/inf"),
        (["--rgb", str(rgb_path), "--depth", str(zero)], "zero.png"),
        ([*pair, "--intrinsics", str(bad_k)], "bad.json"),
        ([*pair, "--mask", str(small_mask)], "ok_Depth.png: mask is 20x20 but depth is 57x43"),
        ([*pair, "--out-placeholder", str(a_file)], "plainfile"),
    ]


def test_cli_bad_inputs_exit_2_with_one_line_and_no_outputs(tmp_path, checkpoint,
                                                            capsys) -> None:
    for i, (args, needle) in enumerate(_bad_cases(tmp_path)):
        out = tmp_path / f"out{i}"
        if "--out-placeholder" in args:
            out = Path(args[-1])
            args = args[:-2]
        code, err = _complete(["--checkpoint", str(checkpoint), *args, "--out", str(out)], capsys)
        lines = err.strip().splitlines()
        assert code == 2, (args, err)
        assert len(lines) == 1 and needle in lines[0] and "Traceback" not in err, (args, err)
        if out.name != "plainfile":
            assert not out.exists(), args


def _corrupt_pngs(folder: Path, good: Path) -> dict[str, Path]:
    """PNGs that make OpenCV print its own lines: a flipped byte in the compressed rows
    (libpng's "IDAT: CRC error") and the bare signature (OpenCV's WARN and ERROR lines)."""
    data = bytearray(good.read_bytes())
    data[len(data) // 2] ^= 0xFF
    flipped, bare = folder / "flipped.png", folder / "bare.png"
    flipped.write_bytes(bytes(data))
    bare.write_bytes(bytes(data[:8]))
    return {"flipped": flipped, "bare": bare}


def test_cli_corrupt_png_prints_exactly_one_line(tmp_path, checkpoint) -> None:
    """Run as a process: OpenCV and libpng write to the process's stderr, which capsys
    does not see."""
    rgb_path, depth_path, _, _ = _write_pair(tmp_path / "ok", "ok")
    src = str(Path(tode.__file__).parents[1])
    env = {**os.environ, "PYTHONPATH": os.pathsep.join([src, os.environ.get("PYTHONPATH", "")])}
    cases = [(["--rgb", str(bad), "--depth", str(depth_path)], bad)
             for bad in _corrupt_pngs(tmp_path, rgb_path).values()]
    cases += [(["--rgb", str(rgb_path), "--depth", str(bad)], bad)
              for bad in _corrupt_pngs(tmp_path / "ok", depth_path).values()]
    for args, bad in cases:
        out = tmp_path / "out"
        run = subprocess.run([sys.executable, "-m", "tode.cli", "complete", "--checkpoint",
                              str(checkpoint), *args, "--out", str(out)],
                             env=env, capture_output=True, text=True, timeout=300)
        lines = run.stderr.strip().splitlines()
        assert run.returncode == 2, (args, run.stderr)
        assert len(lines) == 1 and str(bad) in lines[0], (args, run.stderr)
        assert not out.exists()


def test_cli_folder_with_a_bad_frame(tmp_path, checkpoint, capsys) -> None:
    root = tmp_path / "rs"
    _write_pair(root, "a", seed=1)
    _write_pair(root, "b", seed=2)
    cv2.imwrite(str(root / "b_Depth.png"), np.zeros((43, 57), np.uint16))
    out = tmp_path / "out"
    code, err = _complete(["--checkpoint", str(checkpoint), "--folder", str(root),
                           "--out", str(out)], capsys)
    assert code == 2 and "b_Depth.png" in err and len(err.strip().splitlines()) == 1
    assert not out.exists()
    # the old spelling of raise still stops at the bad frame, with a note
    code, err = _complete(["--checkpoint", str(checkpoint), "--folder", str(root),
                           "--out", str(out), "--on-error", "fail"], capsys)
    assert code == 2 and err.startswith("note: --on-error fail is deprecated")
    assert "b_Depth.png" in err and not out.exists()
    code, err = _complete(["--checkpoint", str(checkpoint), "--folder", str(root), "--out",
                           str(out), "--on-error", "skip", "--no-viz"], capsys)
    assert code == 0 and "b_Depth.png" in err
    assert sorted(p.name for p in out.iterdir()) == ["a_depth.png", MANIFEST_NAME]


def _folder_of(root: Path, stems: list[str]) -> None:
    for seed, stem in enumerate(stems):
        _write_pair(root, stem, seed=seed)
    _intrinsics(root / "intrinsics.json")


def test_cli_decodes_and_resizes_each_frame_once(tmp_path, checkpoint, capsys,
                                                 monkeypatch) -> None:
    from tode.data import capture as folder
    from tode.deploy.runners import TorchRunner

    root = tmp_path / "rs"
    _folder_of(root, ["a", "b", "c"])
    colour = _count_calls(monkeypatch, folder, "read_rgb")
    depth = _count_calls(monkeypatch, folder, "read_depth_file")
    resized = _count_calls(monkeypatch, Preprocessing, "network_inputs")
    checks = _count_calls(monkeypatch, completer_module, "check_policy")
    passes = _count_calls(monkeypatch, TorchRunner, "__call__")
    code, err = _complete(["--checkpoint", str(checkpoint), "--engine", "torch", "--folder",
                           str(root), "--out", str(tmp_path / "o"), "--no-viz", "--policy",
                           "fill-missing", "--batch-size", "2"], capsys)
    assert code == 0, err
    assert Counter(colour) == {root / f"{s}_Color.png": 1 for s in "abc"}
    assert Counter(depth) == {root / f"{s}_Depth.png": 1 for s in "abc"}
    assert len(resized) == 3  # once per frame
    assert checks == ["fill-missing"]  # once for the run (when the completer is built)
    assert len(passes) == 2  # batches of 2 + 1
    assert sorted(p.name for p in (tmp_path / "o").iterdir()) == [
        "a.ply", "a_depth.png", "b.ply", "b_depth.png", "c.ply", "c_depth.png",
        MANIFEST_NAME]


def test_cli_a_bad_frame_after_completed_ones_leaves_no_output(tmp_path, checkpoint,
                                                               capsys) -> None:
    """Frames a and b are completed and written before c is read: the run still leaves
    nothing of its own behind (the folder's earlier files stay as they were)."""
    root = tmp_path / "rs"
    _folder_of(root, ["a", "b", "c"])
    out = tmp_path / "out"
    out.mkdir()
    (out / "mine.txt").write_text("the user's")
    bad = {"zero": lambda p: cv2.imwrite(str(p), np.zeros((43, 57), np.uint16)),
           "garbage": lambda p: p.write_bytes(b"not a png")}
    for name, spoil in bad.items():
        spoil(root / "c_Depth.png")
        for target in (out, tmp_path / f"new-{name}"):
            code, err = _complete(["--checkpoint", str(checkpoint), "--folder", str(root),
                                   "--out", str(target), "--batch-size", "1"], capsys)
            lines = err.strip().splitlines()
            assert code == 2 and len(lines) == 1 and "c_Depth.png" in lines[0], (name, err)
            assert not (tmp_path / f"new-{name}").exists()
            assert [p.name for p in out.iterdir()] == ["mine.txt"]
            assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "rs"]



def test_no_progress_hides_the_bar_of_complete_and_live(tmp_path, checkpoint, capsys,
                                                        monkeypatch) -> None:
    from tode.deploy import loop
    from tode.robots import cli_live

    root = tmp_path / "rs"
    for i in range(2):
        _write_pair(root, f"frame{i}", seed=i)
    _intrinsics(root / "intrinsics.json")
    seen: list = []
    real = loop.complete_frames

    def recording(*args, progress=None, **kwargs):
        seen.append(progress.disable)
        return real(*args, progress=progress, **kwargs)

    monkeypatch.setattr(loop, "complete_frames", recording)
    for flags, out in (([], "shown"), (["--no-progress"], "hidden")):
        code, err = _complete(["--checkpoint", str(checkpoint), "--folder", str(root),
                               "--out", str(tmp_path / out), *flags], capsys)
        assert code == 0, err
    # a terminal decides (None) without the flag; never a bar with it
    assert seen == [None, True]
    live = cli_live.build_parser()
    assert live.parse_args(["--no-progress"]).no_progress
    assert not live.parse_args([]).no_progress


def test_sigmoid_matches_float64_and_never_overflows():
    """The completer's logit -> probability: 1 / (1 + exp(-x)) worked out in float64, to
    float32's precision, for logits from -1e30 to 1e30 without a floating-point warning
    (the clip keeps exp finite) and without touching its input."""
    logit = np.array([[-1e30, -1e3, -80.5, -20.0, -1.0, 0.0, 0.5, 17.0, 90.0, 1e30]],
                     np.float32)
    before = logit.copy()
    with np.errstate(all="raise"):
        probability = completer_module._sigmoid(logit)
    expected = 1.0 / (1.0 + np.exp(-np.clip(logit.astype(np.float64), -700, 700)))
    assert probability.dtype == np.float32
    np.testing.assert_allclose(probability, expected, rtol=1e-6, atol=1e-34)
    np.testing.assert_array_equal(logit, before)
