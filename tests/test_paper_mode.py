"""Paper mode: given the same files, tode computes what the authors' code computes (their
objective, their TransCG preprocessing, their metric), compared with the independent
re-statements in tests/authors_reference.py; plus the fixes listed in docs/training.md."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch
import yaml
from authors_reference import (
    authors_loss,
    authors_metrics,
    authors_transcg_frame,
    scene_type,
)
from data_fixtures import TRANSCG_K, TRANSCG_SCALE, write_transcg

from tode.data import open_dataset
from tode.data import transforms as T
from tode.data.preprocess import AUTHORS_PREPROCESSING, Preprocessing
from tode.engine import config as engine_config
from tode.losses import TodeLoss
from tode.metrics import compute_metrics
from tode.models import build_model

ROOT = Path(__file__).resolve().parents[1]
LOSS_REL_TOL = 1e-4
GRAD_REL_TOL = 1e-3
COLOUR_TOL = 1.0 / 255.0


def _frames(seed: int = 0, n: int = 3, h: int = 48, w: int = 64
            ) -> tuple[torch.Tensor, ...]:
    """Smooth GT with invalid patches (also on the border), a mask touching the border,
    a noisy prediction and K."""
    g = torch.Generator().manual_seed(seed)
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float64),
                          torch.arange(w, dtype=torch.float64), indexing="ij")
    gt = (0.7 + 0.004 * u + 0.002 * v + 0.05 * torch.sin(u / 5)).repeat(n, 1, 1)
    gt[:, 5:9, 10:16] = 0.0
    gt[:, 0, 30:40] = 0.0
    gt[:, :, -1][:, 20:26] = 0.0
    mask = torch.zeros(n, h, w, dtype=torch.bool)
    mask[:, 15:35, 0:25] = True
    mask[:, 30:48, 40:64] = True
    pred = (gt + 0.03 * torch.randn(gt.shape, generator=g, dtype=torch.float64)).clamp_min(0)
    K = torch.tensor([[60.0, 0, 31.5], [0, 60.0, 23.5], [0, 0, 1]], dtype=torch.float64)
    return pred, gt, mask, K.expand(n, 3, 3).contiguous()


def test_tode_loss_is_the_authors_objective_in_value_and_gradient() -> None:
    pred, gt, mask, K = _frames()
    ours_pred = pred.clone()[:, None].requires_grad_(True)
    theirs_pred = pred.clone().requires_grad_(True)
    ours = TodeLoss("l1", beta=0.1)(ours_pred, gt[:, None], mask[:, None], K)["loss"]
    theirs = authors_loss(theirs_pred, gt, mask, K, beta=0.1)
    ours.backward()
    theirs.backward()
    assert ours.item() == pytest.approx(theirs.item(), rel=LOSS_REL_TOL)
    g_ours, g_theirs = ours_pred.grad[:, 0], theirs_pred.grad
    assert ((g_ours - g_theirs).norm() / g_theirs.norm()).item() < GRAD_REL_TOL


@pytest.fixture(scope="module")
def transcg_full(tmp_path_factory: pytest.TempPathFactory) -> Path:
    root = tmp_path_factory.mktemp("paper") / "transcg"
    write_transcg(root, size=(1280, 720), scenes={1: "cluttered", 2: "isolated"},
                  splits={"train": [1, 2]}, perspectives=1)
    # the authors' code reads the collector's 1280x720 K
    for c, model in ((1, "D435"), (2, "L515")):
        np.save(root / "camera_intrinsics" / f"{c}-camIntrinsics-{model}.npy", TRANSCG_K[c])
    return root


def test_transcg_frames_are_the_authors_tensors(transcg_full: Path) -> None:
    dataset = open_dataset("transcg", transcg_full, "train", size=(320, 240),
                           depth_range=(0.0, 10.0), rgb_resize="bilinear")
    assert len(dataset) == 4
    for index in range(len(dataset)):
        item = dataset[index]
        folder = Path(item["meta"]["source"]).parent
        camera = 1 if item["meta"]["camera"] == "d435" else 2
        theirs = authors_transcg_frame(folder, camera, TRANSCG_K[camera], TRANSCG_SCALE[camera],
                                       scene_type(transcg_full, folder.parent.name))
        assert np.abs(item["rgb"].numpy() - theirs["rgb"]).max() <= COLOUR_TOL
        assert np.array_equal(item["depth"][0].numpy(), theirs["depth"])
        assert np.array_equal(item["depth_gt"][0].numpy(), theirs["depth_gt"])
        assert np.allclose(item["K"].numpy(), theirs["K"], rtol=1e-6, atol=0)
        valid = theirs["depth_gt"] > 0
        assert np.array_equal(item["mask"][0].numpy()[valid], theirs["mask"][valid])
    # area averaging is what the option changes: far beyond 1/255 on this noise
    area = open_dataset("transcg", transcg_full, "train", size=(320, 240),
                        depth_range=(0.0, 10.0), rgb_resize="area")[0]["rgb"]
    bilinear = dataset[0]["rgb"]
    assert (area - bilinear).abs().max().item() > 10 * COLOUR_TOL


def test_tode_protocol_is_the_authors_metric_code_with_an_empty_frame() -> None:
    g = torch.Generator().manual_seed(1)
    n, h, w = 12, 240, 320
    gt = 0.5 + torch.rand(n, h, w, generator=g, dtype=torch.float64)
    gt[:, :20] = 0.0
    pred = gt + 0.05 * torch.randn(n, h, w, generator=g, dtype=torch.float64)
    mask = torch.rand(n, h, w, generator=g) > 0.6
    mask[4] = False  # one frame without any transparent pixel
    ours = compute_metrics(pred, gt, mask, "tode")
    theirs = authors_metrics(pred, gt, mask)
    for key, value in theirs.items():
        assert ours[key] == pytest.approx(value, rel=1e-9, abs=1e-12), key
    assert ours["frames"] == 12 and ours["empty_frames"] == 1
    # the other protocols leave the empty frame out (a 12/11 difference)
    other = compute_metrics(pred, gt, mask, "cleargrasp")
    assert other["frames"] == 11 and other["empty_frames"] == 1
    assert other["rmse"] == pytest.approx(ours["rmse"] * 12 / 11, rel=1e-3)


@pytest.mark.parametrize("bad", [0.0, -0.0, -0.5, float("nan")])
def test_a_prediction_at_or_below_zero_is_never_a_delta_hit(bad: float) -> None:
    gt = torch.full((1, 1, 240, 320), 1.0)
    pred = torch.full_like(gt, bad)
    mask = torch.ones_like(gt, dtype=torch.bool)
    for protocol in ("transcg", "cleargrasp", "tode"):
        out = compute_metrics(pred, gt, mask, protocol)
        assert out["delta_105"] == out["delta_110"] == out["delta_125"] == 0.0


@pytest.mark.parametrize("name,options", [
    ("tode", {}), ("tode", {"residual": "raw"}), ("tode", {"residual": "filled"}),
    ("dfnet", {}), ("rgbd-fcn", {})])
def test_bf16_autocast_keeps_the_output_in_float32(name: str, options: dict) -> None:
    torch.manual_seed(0)
    model = build_model(name, **options).eval()
    rgb = torch.rand(1, 3, 48, 64)
    depth = 0.8 + 0.4 * torch.rand(1, 1, 48, 64)
    depth[..., 10:20, 10:30] = 0.0
    with torch.no_grad(), torch.autocast("cpu", dtype=torch.bfloat16):
        out = model(rgb, depth)
    assert out.dtype == torch.float32
    # not rounded to bf16 steps (7.8 mm between 1 and 2 m): most values sit between them
    positive = out[out > 0]
    assert (positive != positive.to(torch.bfloat16).float()).float().mean() > 0.9


def test_depth_augmentation_is_the_authors(monkeypatch: pytest.MonkeyPatch) -> None:
    h, w = 60, 80
    mask = np.zeros((h, w), dtype=bool)
    mask[10:40, 20:60] = True  # 1200 pixels: int(0.4%) = 4 centres
    depth = np.full((h, w), 1.0, dtype=np.float32)
    item = {"rgb": torch.zeros(3, h, w), "depth": torch.from_numpy(depth)[None],
            "depth_gt": torch.full((1, h, w), 0.9), "mask": torch.from_numpy(mask)[None],
            "K": torch.eye(3), "meta": {}}
    seen: dict[str, object] = {}
    real_inpaint, real_labels = T.cv2.inpaint, T._ellipse_labels

    def inpaint(src: np.ndarray, where: np.ndarray, radius: float, flags: int) -> np.ndarray:
        seen["radius"], seen["flags"] = radius, flags
        return real_inpaint(src, where, radius, flags)

    def labels(shape: tuple[int, int], centres: np.ndarray, rng: np.random.Generator
               ) -> np.ndarray:
        seen["centres"] = centres
        return real_labels(shape, centres, rng)

    calls: list[dict] = []

    class Recording:
        """A generator that records the keyword arguments of its choice() calls."""

        def __init__(self) -> None:
            self.rng = np.random.default_rng(0)

        def __getattr__(self, name: str) -> object:
            return getattr(self.rng, name)

        def choice(self, *args: object, **kwargs: object) -> np.ndarray:
            calls.append(kwargs)
            return self.rng.choice(*args, **kwargs)

    rng = Recording()
    monkeypatch.setattr(T.cv2, "inpaint", inpaint)
    monkeypatch.setattr(T, "_ellipse_labels", labels)
    out = T.InpaintEllipseDepth()(item, rng)
    assert seen["radius"] == 5 and seen["flags"] == T.cv2.INPAINT_NS
    assert len(seen["centres"]) == int(0.004 * mask.sum()) == 4
    assert calls[0]["replace"] is True
    assert torch.equal(out["depth"][0][~torch.from_numpy(mask)], torch.ones(h * w - 1200))
    # a mask under 250 pixels gets no ellipse: the region stays zeroed
    small = dict(item, mask=torch.zeros(1, h, w, dtype=torch.bool))
    small["mask"][0, :10, :20] = True
    out = T.InpaintEllipseDepth()(small, np.random.default_rng(0))
    assert out["depth"][0, :10, :20].abs().max() == 0.0


def _yaml(name: str) -> dict:
    return yaml.safe_load((ROOT / "configs" / name).read_text())


@pytest.mark.parametrize("name,depth_aug", [("transcg.yaml", False),
                                            ("cleargrasp_ood_to_cleargrasp.yaml", True),
                                            ("cleargrasp_ood_to_transcg.yaml", True)])
def test_paper_configs_are_the_authors(name: str, depth_aug: bool) -> None:
    raw = _yaml(name)
    config = engine_config.config_from_dict(raw)
    data, optim, schedule = config.data, config.optim, config.schedule
    assert data.preprocessing == AUTHORS_PREPROCESSING and data.augment
    assert data.depth_augmentation is depth_aug and data.batch_size == 16
    assert (config.loss.depth_loss, config.loss.beta) == ("l1", 0.1)
    assert (optim.lr, optim.weight_decay) == (1e-3, 0.05)
    assert (schedule.milestones, schedule.gamma) == ([20, 30, 35], 0.1)
    assert config.trainer.epochs == 40 and config.eval.protocol == "tode"
    assert config.model.options == {}


class _Recorder:
    """A runner that records the network inputs it is given and returns the depth."""

    def __init__(self) -> None:
        self.inputs: list[tuple[np.ndarray, np.ndarray]] = []

    def __call__(self, rgb: np.ndarray, depth: np.ndarray) -> np.ndarray:
        self.inputs.append((rgb.copy(), depth.copy()))
        return depth


@pytest.mark.parametrize("rgb_resize", ["bilinear", "area"])
def test_readers_eval_and_completer_feed_the_network_the_same_inputs(
        transcg_full: Path, rgb_resize: str) -> None:
    from tode.data.io import read_depth_png_units, read_rgb
    from tode.deploy import DepthCompleter

    size, depth_range = (320, 240), (0.55, 1.2)  # a range that cuts both ends
    dataset = open_dataset("transcg", transcg_full, "train", size=size, camera="d435",
                           depth_range=depth_range, rgb_resize=rgb_resize)
    item = dataset[0]
    folder = Path(item["meta"]["source"]).parent
    # tode eval: the reader limits the input depth by the same rule, GT is left unlimited
    evaluated = open_dataset("transcg", transcg_full, "train", camera="d435", limit_gt=False,
                             preprocessing=Preprocessing(size, depth_range, rgb_resize))[0]
    unlimited = open_dataset("transcg", transcg_full, "train", size=size, camera="d435",
                             depth_range=None, rgb_resize=rgb_resize)[0]
    runner = _Recorder()
    completer = DepthCompleter(runner, size, depth_range, rgb_resize=rgb_resize)
    completer(read_rgb(folder / "rgb1.png"), read_depth_png_units(folder / "depth1.png"),
              depth_scale=TRANSCG_SCALE[1])
    rgb_net, depth_net = runner.inputs[0]
    assert np.array_equal(rgb_net[0], item["rgb"].numpy())
    assert np.array_equal(depth_net[0], item["depth"].numpy())
    assert torch.equal(evaluated["depth"], item["depth"])
    assert torch.equal(evaluated["depth_gt"], unlimited["depth_gt"])
    assert not torch.equal(unlimited["depth_gt"], item["depth_gt"])  # the range cut GT too
    assert torch.equal(evaluated["rgb"], item["rgb"])
    kept = item["depth"][item["depth"] > 0]
    assert kept.min() >= depth_range[0] and kept.max() <= depth_range[1]
