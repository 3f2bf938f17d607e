"""Augmentations: geometry stays consistent with K, colour maths, depth fills, seeding."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from torch.utils.data import DataLoader

sys.path.insert(0, str(Path(__file__).parent))
import data_fixtures as fx

from tode.data import collate, open_dataset
from tode.data import transforms as T
from tode.data.sample import RawFrame
from tode.engine.config import config_from_dict
from tode.engine.datamodule import open_configured
from tode.errors import InputError
from tode.geometry import backproject


def make_item(width: int = 8, height: int = 6, seed: int = 0) -> dict:
    rng = np.random.default_rng(seed)
    depth = torch.from_numpy(rng.uniform(0.5, 1.5, (1, height, width)).astype(np.float32))
    mask = torch.zeros(1, height, width, dtype=torch.bool)
    mask[:, 1:4, 2:5] = True
    return {"rgb": torch.from_numpy(rng.random((3, height, width)).astype(np.float32)),
            "depth": depth, "depth_gt": depth * 1.01, "mask": mask,
            "K": torch.tensor([[7.0, 0, 3.2], [0, 6.0, 2.1], [0, 0, 1]]),
            "meta": {"source": "x.png", "index": 0, "epoch": 0}}


class Always:
    """Stand-in generator: every draw fires (random() = 0), uniform() = its upper bound,
    integers() = the lowest value, choice() = the first option."""

    def random(self, size=None):
        return 0.0 if size is None else np.zeros(size)

    def uniform(self, low=0.0, high=1.0, size=None):
        return high if size is None else np.full(size, high, dtype=np.float64)

    def integers(self, low, high=None, size=None):
        return 0 if high is None else low

    def choice(self, n, p=None):
        return 0


class LargestSigma:
    """Generator whose scalar draws are their maximum; normal draws are real ones."""

    def __init__(self) -> None:
        self.rng = np.random.default_rng(0)

    def random(self):
        return 1.0

    def uniform(self, low, high):
        return high

    def standard_normal(self, shape):
        return self.rng.standard_normal(shape)


def points(item: dict) -> np.ndarray:
    pts = backproject(item["depth"][None], item["K"][None])[0]
    return pts.reshape(3, -1).T.numpy()


def test_horizontal_flip_mirrors_the_point_cloud() -> None:
    item = make_item()
    out = T.RandomHorizontalFlip(p=1.0)(dict(item), Always())
    assert torch.equal(out["depth"], item["depth"].flip(-1))
    assert torch.equal(out["mask"], item["mask"].flip(-1))
    assert out["K"][0, 2].item() == pytest.approx(8 - 1 - 3.2)
    # the flipped image with the flipped K sees the mirrored scene: x -> -x, y and z kept
    before = points(item).reshape(6, 8, 3)
    after = points(out).reshape(6, 8, 3)
    np.testing.assert_allclose(after[:, ::-1] * [-1, 1, 1], before, atol=1e-5)


def test_vertical_flip_mirrors_y() -> None:
    item = make_item()
    out = T.RandomVerticalFlip(p=1.0)(dict(item), Always())
    before = points(item).reshape(6, 8, 3)
    after = points(out).reshape(6, 8, 3)
    np.testing.assert_allclose(after[::-1] * [1, -1, 1], before, atol=1e-5)


def test_crop_keeps_points() -> None:
    item = make_item(width=10, height=8)
    rng = np.random.default_rng(1)
    out = T.RandomCrop((5, 4))(dict(item), rng)
    assert out["depth"].shape == (1, 4, 5)
    full = points(item).reshape(8, 10, 3)
    cropped = points(out).reshape(4, 5, 3)
    top = round(item["K"][1, 2].item() - out["K"][1, 2].item())
    left = round(item["K"][0, 2].item() - out["K"][0, 2].item())
    np.testing.assert_allclose(cropped, full[top:top + 4, left:left + 5], atol=1e-5)
    with pytest.raises(ValueError, match="larger than the image"):
        T.RandomCrop((20, 4))(dict(item), rng)


def test_hls_hue_shift_turns_red_into_green() -> None:
    item = make_item()
    item["rgb"] = torch.zeros(3, 6, 8)
    item["rgb"][0] = 1.0  # pure red
    out = T.HLSJitter(hue=1 / 3, lightness=0, saturation=0)(dict(item), Always())
    np.testing.assert_allclose(out["rgb"][:, 0, 0].numpy(), [0, 1, 0], atol=1e-5)
    grey = dict(item, rgb=torch.full((3, 6, 8), 0.5))
    lighter = T.HLSJitter(hue=0, lightness=0.1, saturation=0)(grey, Always())
    np.testing.assert_allclose(lighter["rgb"].numpy(), 0.6, atol=1e-5)


def test_noise_and_blur() -> None:
    item = make_item(width=64, height=64)
    item["rgb"] = torch.full((3, 64, 64), 0.5)
    noisy = T.GaussianNoise(max_level=0.1)(dict(item), LargestSigma())  # sigma = 1 x 0.1
    diff = (noisy["rgb"] - 0.5).numpy()
    assert diff.std() == pytest.approx(0.1, rel=0.1)
    assert np.array_equal(diff[0], diff[1])  # the same noise on every channel
    dot = dict(item, rgb=torch.zeros(3, 64, 64))
    dot["rgb"][:, 32, 32] = 1.0
    blurred = T.MotionBlur(sizes=(5,))(dot, Always())["rgb"][0].numpy()
    assert np.count_nonzero(blurred) == 5  # a 5-pixel line
    assert set(np.nonzero(blurred)[0]) == {32} or set(np.nonzero(blurred)[1]) == {32}
    np.testing.assert_allclose(blurred.sum(), 1.0, rtol=1e-5)


def test_inpaint_ellipse_fills_only_the_mask_with_inpainted_or_gt() -> None:
    height, width = 60, 80
    mask = torch.zeros(1, height, width, dtype=torch.bool)
    mask[:, 10:50, 20:60] = True
    item = {"rgb": torch.zeros(3, height, width), "mask": mask,
            "depth": torch.where(mask, torch.tensor(0.0), torch.tensor(1.0)),
            "depth_gt": torch.where(mask, torch.tensor(0.7), torch.tensor(1.0)),
            "K": torch.eye(3), "meta": {}}
    out = T.InpaintEllipseDepth(centre_fraction=0.01)(dict(item), np.random.default_rng(3))
    depth = out["depth"][0].numpy()
    inside = depth[mask[0].numpy()]
    np.testing.assert_array_equal(depth[~mask[0].numpy()], 1.0)  # raw kept outside
    # the surroundings are all 1 m, so the 8-bit inpainting gives exactly 1 m
    assert set(np.unique(inside)) <= {0.0, np.float32(0.7), 1.0}
    assert (inside == 1.0).any() and (inside == np.float32(0.7)).any() and (inside == 0).any()


def test_default_recipe_is_seeded_per_index_and_epoch(tmp_path: Path) -> None:
    fx.write_transcg(tmp_path)
    transform = T.default_train_transform(seed=7)
    ds = open_dataset("transcg", tmp_path, transform=transform)
    again = open_dataset("transcg", tmp_path, transform=T.default_train_transform(seed=7))
    other = open_dataset("transcg", tmp_path, transform=T.default_train_transform(seed=8))
    firsts = [ds[i] for i in range(len(ds))]
    for i, item in enumerate(firsts):
        assert torch.equal(item["rgb"], again[i]["rgb"])
        assert torch.equal(item["K"], again[i]["K"])
    assert any(not torch.equal(a["rgb"], other[i]["rgb"]) for i, a in enumerate(firsts))
    ds.set_epoch(1)
    assert any(not torch.equal(a["rgb"], ds[i]["rgb"]) for i, a in enumerate(firsts))
    # flips keep K consistent with the data: flipped principal points appear
    plain = open_dataset("transcg", tmp_path)
    cxs = {round(float(ds[i]["K"][0, 2] - plain[i]["K"][0, 2]), 3) for i in range(len(ds))}
    assert len(cxs) > 1


def test_workers_give_the_same_samples(tmp_path: Path) -> None:
    fx.write_transcg(tmp_path, scenes={1: "cluttered"}, splits={"train": [1]})
    ds = open_dataset("transcg", tmp_path, transform=T.default_train_transform(
        seed=3, depth_augmentation=True))
    ds.set_epoch(2)
    serial = collate([ds[i] for i in range(len(ds))])
    loader = DataLoader(ds, batch_size=len(ds), num_workers=2, collate_fn=collate)
    parallel = next(iter(loader))
    for key in ("rgb", "depth", "K", "mask"):
        assert torch.equal(serial[key], parallel[key])
    assert [m["epoch"] for m in parallel["meta"]] == [2] * len(ds)


def test_colour_dropout_blacks_out_the_colour_only_at_its_rate() -> None:
    item = make_item()
    dropped = T.ColourDropout(0.3)(dict(item), Always())
    assert torch.count_nonzero(dropped["rgb"]) == 0
    for key in ("depth", "depth_gt", "mask", "K"):
        assert torch.equal(dropped[key], item[key])
    rng = np.random.default_rng(5)
    blacked = sum(not T.ColourDropout(0.3)(dict(item), rng)["rgb"].any() for _ in range(2000))
    assert 0.27 < blacked / 2000 < 0.33  # binomial sd at n=2000: 0.010
    recipe = T.default_train_transform(colour_dropout=0.3)
    assert isinstance(recipe.transforms[-1], T.ColourDropout)
    assert not any(isinstance(t, T.ColourDropout) for t in T.default_train_transform().transforms)
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        T.ColourDropout(1.5)


def test_depth_dropout_empties_the_depth_only_at_its_rate_and_never_with_the_colour() -> None:
    item = make_item()
    dropped = T.DepthDropout(0.3)(dict(item), Always())
    assert torch.count_nonzero(dropped["depth"]) == 0 and torch.count_nonzero(item["depth"])
    for key in ("rgb", "depth_gt", "mask", "K"):
        assert torch.equal(dropped[key], item[key])
    rng = np.random.default_rng(6)
    emptied = sum(not T.DepthDropout(0.3)(dict(item), rng)["depth"].any() for _ in range(2000))
    assert 0.27 < emptied / 2000 < 0.33  # binomial sd at n=2000: 0.010
    # after the colour's dropout: a frame keeps at least one input, and the depth is
    # emptied on 0.3 of the frames whose colour was kept
    recipe = T.default_train_transform(colour_dropout=0.3, depth_dropout=0.3)
    assert [type(t) for t in recipe.transforms[-2:]] == [T.ColourDropout, T.DepthDropout]
    both = T.Compose([T.ColourDropout(0.3), T.DepthDropout(0.3)])
    outcomes = [both(dict(item), rng) for _ in range(2000)]
    no_colour = [not o["rgb"].any() for o in outcomes]
    no_depth = [not o["depth"].any() for o in outcomes]
    assert not any(c and d for c, d in zip(no_colour, no_depth, strict=True))
    assert 0.27 < sum(no_colour) / 2000 < 0.33
    assert 0.18 < sum(no_depth) / 2000 < 0.24  # 0.3 x 0.7 = 0.21, sd 0.009
    assert not any(isinstance(t, T.DepthDropout) for t in T.default_train_transform().transforms)
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        T.DepthDropout(-0.1)


class FixedDraws(Always):
    """Every probability fires; integer draws are the given values (a pair for a shift)."""

    def __init__(self, integers: object) -> None:
        self.values = integers

    def integers(self, low, high=None, size=None):
        return self.values


def test_aspect_squash_stretches_a_16_9_band_to_the_frame_with_k_exact() -> None:
    item = make_item(width=16, height=12)
    out = T.AspectSquash(0.5)(dict(item), FixedDraws(2))
    # band: 16 / (16/9) = 9 rows from row 2, stretched to 12 (nearest: source row
    # 2 + floor(y * 9 / 12))
    rows = 2 + np.floor(np.arange(12) * 9 / 12).astype(int)
    for key in ("depth", "depth_gt", "mask"):
        assert out[key].shape == item[key].shape and out[key].dtype == item[key].dtype
        assert torch.equal(out[key], item[key][:, rows])
    assert out["rgb"].shape == (3, 12, 16)
    # bilinear: the mean of a column stays within the band's range of that column
    band = item["rgb"][:, 2:11]
    assert torch.all(out["rgb"] >= band.amin(1, keepdim=True) - 1e-6)
    assert torch.all(out["rgb"] <= band.amax(1, keepdim=True) + 1e-6)
    expected_K = np.array([[7.0, 0, 3.2], [0, 6.0 * 12 / 9, (2.1 - 2) * 12 / 9], [0, 0, 1]])
    np.testing.assert_allclose(out["K"].numpy(), expected_K, rtol=1e-6)


def test_aspect_squash_leaves_wide_frames_and_unlucky_draws_alone() -> None:
    wide = make_item(width=16, height=8)  # 2:1 is wider than 16:9
    out = T.AspectSquash(1.0)(dict(wide), FixedDraws(0))
    for key in ("rgb", "depth", "mask", "K"):
        assert torch.equal(out[key], wide[key])
    item = make_item(width=16, height=12)
    kept = T.AspectSquash(0.0)(dict(item), np.random.default_rng(0))
    assert torch.equal(kept["depth"], item["depth"])
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        T.AspectSquash(2.0)


def test_colour_shift_moves_the_colour_against_everything_else() -> None:
    item = make_item(width=8, height=6)
    out = T.ColourShift(3)(dict(item), FixedDraws(np.array([2, -1])))
    rgb = item["rgb"].numpy()
    for y in range(6):
        for x in range(8):
            # content moves right by 2 and up by 1; the edges repeat
            src_y, src_x = min(max(y + 1, 0), 5), min(max(x - 2, 0), 7)
            np.testing.assert_array_equal(out["rgb"][:, y, x].numpy(), rgb[:, src_y, src_x])
    for key in ("depth", "depth_gt", "mask", "K"):
        assert torch.equal(out[key], item[key])
    shifts = {tuple(int(v) for v in np.random.default_rng(i).integers(-3, 4, 2))
              for i in range(200)}
    assert max(max(abs(a), abs(b)) for a, b in shifts) == 3
    with pytest.raises(ValueError, match=">= 0"):
        T.ColourShift(-1)


def test_the_recipe_places_the_synthetic_to_real_steps() -> None:
    recipe = T.default_train_transform(photometric=0.5, aspect_squash=0.5, colour_shift=2,
                                       colour_dropout=0.3)
    kinds = [type(t) for t in recipe.transforms]
    assert kinds[:2] == [T.AspectSquash, T.PhotometricAugment]
    assert kinds[-2:] == [T.ColourShift, T.ColourDropout]
    plain = [type(t) for t in T.default_train_transform().transforms]
    assert T.AspectSquash not in plain and T.ColourShift not in plain


def _flat_scene(seed: int) -> dict:
    """A 64x48 table at 1 m with a 0.1 m-tall opaque box and a glass cup (mask) that the
    sensor lost (raw depth 0 there)."""
    height, width = 48, 64
    gt = np.full((height, width), 1.0, np.float32)
    gt[10:22, 8:24] = 0.9          # the opaque box
    gt[26:40, 36:52] = 0.92        # the glass cup
    mask = np.zeros((height, width), bool)
    mask[26:40, 36:52] = True
    raw = np.where(mask, 0.0, gt).astype(np.float32)
    rng = np.random.default_rng(seed)
    return {"rgb": torch.from_numpy(rng.random((3, height, width)).astype(np.float32)),
            "depth": torch.from_numpy(raw)[None], "depth_gt": torch.from_numpy(gt)[None],
            "mask": torch.from_numpy(mask)[None],
            "K": torch.tensor([[50.0, 0, 32], [0, 50.0, 24], [0, 0, 1]]),
            "meta": {"source": "x.png", "index": 0, "epoch": 0}}


def test_failure_swap_decouples_holes_from_the_glass() -> None:
    item = _flat_scene(0)
    mask = item["mask"][0].numpy()
    box = np.zeros_like(mask)
    box[10:22, 8:24] = True
    on_box, through, share = [], [], []
    for seed in range(40):
        out = T.FailureSwap(1.0)(dict(item), np.random.default_rng(seed))
        for key in ("rgb", "depth_gt", "mask", "K"):
            assert torch.equal(out[key], item[key])
        depth = out["depth"][0].numpy()
        lost = (depth == 0) & ~mask
        # false holes only where the raw depth was, and a share of the outside in range
        share.append(lost.sum() / (~mask).sum())
        assert np.array_equal(depth[~mask & ~lost], item["depth"][0].numpy()[~mask & ~lost])
        on_box.append(lost[box].mean())
        if (depth[mask] > 0).any():
            # the one glass region is read through: the table's 1 m behind it, no holes
            assert (depth[mask] > 0).all()
            through.append(float(np.median(depth[mask])))
    assert T.FALSE_HOLE_SHARE[0] - 0.01 <= min(share) and max(share) <= T.FALSE_HOLE_SHARE[1] + 0.01
    # the box is 6% of the outside but draws far more than its share of the holes
    assert np.mean(on_box) > 3 * np.mean(share)
    # each glass region is read through with probability SEE_THROUGH_REGION_SHARE (0.5)
    assert 10 <= len(through) <= 30
    np.testing.assert_allclose(through, 1.0, atol=0.01)


def test_failure_swap_off_and_rate() -> None:
    item = _flat_scene(1)
    assert T.FailureSwap(0.0)(dict(item), np.random.default_rng(0))["depth"] is item["depth"]
    changed = sum(not torch.equal(T.FailureSwap(0.3)(dict(item), np.random.default_rng(s))
                                  ["depth"], item["depth"]) for s in range(400))
    # a frame is changed when either of two independent p=0.3 draws fires (the see-through
    # one only when its region is chosen, half the time): 1 - 0.7 * (1 - 0.15) = 0.405
    assert 0.33 < changed / 400 < 0.48  # binomial sd at n=400: 0.025
    assert any(isinstance(t, T.FailureSwap)
               for t in T.default_train_transform(failure_swap=0.5).transforms)
    assert not any(isinstance(t, T.FailureSwap) for t in T.default_train_transform().transforms)
    with pytest.raises(ValueError, match="in \\[0, 1\\]"):
        T.FailureSwap(-0.1)


def make_raw(width: int = 16, height: int = 12) -> RawFrame:
    rng = np.random.default_rng(4)
    return RawFrame(rgb=rng.integers(0, 256, (height, width, 3), dtype=np.uint8),
                    depth=rng.uniform(0.4, 1.2, (height, width)).astype(np.float32),
                    depth_gt=rng.uniform(0.4, 1.2, (height, width)).astype(np.float32),
                    mask=rng.random((height, width)) < 0.3,
                    K=np.array([[12.0, 0, 7.5], [0, 12.0, 5.5], [0, 0, 1]]),
                    meta={"source": "x.png", "index": 0, "epoch": 0})


def test_random_zoom_cuts_every_array_alike_and_moves_k() -> None:
    raw = make_raw()
    # the largest factor (uniform at its upper bound: f = 2) at corner (3, 3)
    out = T.RandomZoom(1.0)(raw, FixedDraws(3))
    for name in ("rgb", "depth", "depth_gt", "mask"):
        np.testing.assert_array_equal(getattr(out, name), getattr(raw, name)[3:9, 3:11])
    np.testing.assert_allclose(out.K, [[12.0, 0, 4.5], [0, 12.0, 2.5], [0, 0, 1]])
    assert out.size == (8, 6) and raw.size == (16, 12)
    assert out.meta == raw.meta and out.meta is not raw.meta
    assert T.RandomZoom(0.0)(raw) is raw
    for bad in ({"p": 1.5}, {"p": 0.5, "max_factor": 0.5}):
        with pytest.raises(ValueError):
            T.RandomZoom(**bad)


def test_random_zoom_through_a_dataset_sees_the_same_scene_nearer(tmp_path: Path) -> None:
    fx.write_transcg(tmp_path)
    plain = open_dataset("transcg", tmp_path, camera="d435", size=(64, 48))
    zoomed = open_dataset("transcg", tmp_path, camera="d435", size=(64, 48),
                          raw_transform=T.RandomZoom(1.0, seed=5))
    again = open_dataset("transcg", tmp_path, camera="d435", size=(64, 48),
                         raw_transform=T.RandomZoom(1.0, seed=5))
    factors = []
    for i in range(len(plain)):
        before, after = plain[i], zoomed[i]
        assert after["depth"].shape == before["depth"].shape
        assert torch.equal(after["K"], again[i]["K"])
        factors.append(after["K"][0, 0].item() / before["K"][0, 0].item())
        # every zoomed pixel's ray meets the plain frame within a pixel of a pixel
        # holding the same depth (nearest-neighbour resizes on both sides)
        height, width = before["depth"].shape[-2:]
        v, u = np.mgrid[0:height, 0:width]
        rays = np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
        source = before["K"].double().numpy() @ np.linalg.inv(after["K"].double().numpy()) @ rays
        u0, v0 = np.rint(source[0]).astype(int), np.rint(source[1]).astype(int)
        plain_depth = np.pad(before["depth"][0].numpy(), 1, constant_values=-1.0)
        near = np.stack([plain_depth[v0 + 1 + dv, u0 + 1 + du]
                         for dv in (-1, 0, 1) for du in (-1, 0, 1)])
        assert np.all((near == after["depth"][0].numpy().ravel()).any(axis=0))
    assert all(1.0 <= f <= T.ZOOM_MAX_FACTOR + 0.1 for f in factors)
    assert max(factors) > 1.05
    zoomed.set_epoch(1)
    assert any(not torch.equal(zoomed[i]["K"], again[i]["K"]) for i in range(len(plain)))


def test_the_config_zooms_training_frames_only(tmp_path: Path) -> None:
    fx.write_transcg(tmp_path)
    config = config_from_dict({"data": {"zoom": 1.0, "size": [64, 48], "train": [
        {"kind": "transcg", "root": "fixture", "split": "train"}]}})
    entry = config.data.train[0]
    train = open_configured(entry, {"fixture": tmp_path}, config.data, train=True, seed=2)
    val = open_configured(entry, {"fixture": tmp_path}, config.data, train=False, seed=2)
    assert isinstance(train.raw_transform, T.RandomZoom) and train.raw_transform.p == 1.0
    assert val.raw_transform is None and val.transform is None
    assert not torch.equal(train[0]["K"], val[0]["K"])


def test_random_zoom_draws_apart_from_the_item_transform_of_the_same_seed() -> None:
    # the zoom and the transform get one seed from the config: their first draws (each
    # step's "does it fire") must not be the same numbers, or every frame the transform's
    # first step takes would be zoomed too
    metas = [{"source": "s.png", "index": i, "epoch": 0} for i in range(400)]
    zoom = np.array([T.item_rng(7, m, T.ZOOM_STREAM).random() < 0.5 for m in metas])
    item = np.array([T.item_rng(7, m).random() < 0.5 for m in metas])
    assert 0.4 < (zoom == item).mean() < 0.6
    assert T.item_rng(7, metas[0]).random() == T.item_rng(7, dict(metas[0])).random()


@pytest.mark.parametrize("option", ["transform", "raw_transform"])
def test_a_transform_that_cannot_be_called_is_named(tmp_path: Path, option: str) -> None:
    fx.write_transcg(tmp_path)
    with pytest.raises(InputError, match=f"^{option} must be callable, got int$"):
        open_dataset("transcg", tmp_path, **{option: 3})
