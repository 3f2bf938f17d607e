"""The dataset readers against fixtures written in the public on-disk formats."""

from __future__ import annotations

import json
import logging
import math
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

sys.path.insert(0, str(Path(__file__).parent))
import data_fixtures as fx

from tode.data import collate, kind_options, open_dataset
from tode.data.io import read_exr_depth, read_intrinsics
from tode.errors import InputError


def _by_frame(dataset, key_fn):
    return {key_fn(dataset[i]["meta"]): dataset[i] for i in range(len(dataset))}


def _np(t: torch.Tensor) -> np.ndarray:
    return t.numpy()


def _rgb_u8(item) -> np.ndarray:
    return np.rint(item["rgb"].permute(1, 2, 0).numpy() * 255).astype(np.uint8)


# ---------------------------------------------------------------- ClearGrasp synthetic


@pytest.mark.parametrize("layout", ["RGB", "separate"])
def test_cleargrasp_synthetic_reads_frames(tmp_path: Path, layout: str) -> None:
    expected = fx.write_cleargrasp_synthetic(tmp_path, layout=layout)
    ds = open_dataset("cleargrasp-synthetic", tmp_path)
    items = _by_frame(ds, lambda m: f"{m['object']}/{m['frame']}")
    assert sorted(items) == sorted(expected)
    width, height = fx.SIZE
    fx_expected = (width / 2) / math.tan(1.0 / 2)
    fy_expected = (height / 2) / math.tan(0.6 / 2)
    for key, exp in expected.items():
        item = items[key]
        assert item["rgb"].shape == (3, height, width) and item["rgb"].dtype == torch.float32
        np.testing.assert_array_equal(_rgb_u8(item), exp["rgb"])
        np.testing.assert_array_equal(_np(item["depth_gt"][0]), exp["depth_gt"])
        np.testing.assert_array_equal(_np(item["mask"][0]), exp["mask"])
        # raw input = GT with the transparent pixels zeroed
        np.testing.assert_array_equal(_np(item["depth"][0]),
                                      np.where(exp["mask"], 0, exp["depth_gt"]))
        np.testing.assert_allclose(_np(item["K"]), [[fx_expected, 0, width / 2],
                                                   [0, fy_expected, height / 2], [0, 0, 1]],
                                   rtol=1e-6)
        assert item["meta"]["kind"] == "cleargrasp-synthetic"
        assert item["meta"]["source"].endswith("-rgb.jpg")


def test_cleargrasp_synthetic_default_fov_and_single_object_folder(tmp_path: Path) -> None:
    fx.write_cleargrasp_synthetic(tmp_path, objects=("cup",), fov=None)
    ds = open_dataset("cleargrasp-synthetic", tmp_path / "cup-train")
    assert len(ds) == 2
    K = _np(ds[0]["K"])
    assert K[0, 0] == pytest.approx(32 / math.tan(1.2112585306167603 / 2), rel=1e-6)
    assert K[1, 1] == pytest.approx(24 / math.tan(0.7428327202796936 / 2), rel=1e-6)


# ---------------------------------------------------------------- ClearGrasp real


def test_cleargrasp_real_reads_both_cameras_and_nan_gt(tmp_path: Path) -> None:
    expected = fx.write_cleargrasp_real(tmp_path)
    ds = open_dataset("cleargrasp-real", tmp_path)
    items = _by_frame(ds, lambda m: f"{m['camera']}/{m['frame']}")
    assert sorted(items) == sorted(expected)
    for key, exp in expected.items():
        item = items[key]
        np.testing.assert_array_equal(_rgb_u8(item), exp["rgb"])
        np.testing.assert_array_equal(_np(item["depth"][0]), exp["depth"])
        gt = _np(item["depth_gt"][0])
        assert np.isfinite(gt).all() and (gt[1, :5] == 0).all()  # NaN -> invalid
        np.testing.assert_array_equal(gt, exp["depth_gt"])
        np.testing.assert_array_equal(_np(item["mask"][0]), exp["mask"])
        np.testing.assert_allclose(_np(item["K"]), exp["K_yaml"], rtol=1e-6)


def test_cleargrasp_real_camera_option_and_folder(tmp_path: Path) -> None:
    fx.write_cleargrasp_real(tmp_path)
    d435 = open_dataset("cleargrasp-real", tmp_path, camera="d435")
    assert {d435[i]["meta"]["camera"] for i in range(len(d435))} == {"d435"}
    one = open_dataset("cleargrasp-real", tmp_path / "d415")
    assert len(one) == 2 and one[0]["meta"]["camera"] == "d415"


def test_cleargrasp_real_yaml_at_other_resolution_rescales_K(tmp_path: Path) -> None:
    expected = fx.write_cleargrasp_real(tmp_path, cameras=("d435",), yaml_size=(1280, 720))
    item = open_dataset("cleargrasp-real", tmp_path)[0]
    width, height = fx.SIZE
    # K in the yaml is 921/921/642/359 at 1280x720; the stored images are 64x48
    np.testing.assert_allclose(_np(item["K"]), [[921 * width / 1280, 0, 642 * width / 1280],
                                               [0, 921 * height / 720, 359 * height / 720],
                                               [0, 0, 1]], rtol=1e-6)
    assert next(iter(expected.values()))["yaml_size"] == (1280, 720)


# ---------------------------------------------------------------- Omniverse


def test_omniverse_split_depth_mask_intrinsics(tmp_path: Path) -> None:
    expected = fx.write_omniverse(tmp_path, files=10)
    all_ds = open_dataset("omniverse", tmp_path)
    train = open_dataset("omniverse", tmp_path, "train")
    val = open_dataset("omniverse", tmp_path, "val")
    order = sorted(expected, key=lambda k: str(tmp_path / f"{k}.h5"))
    assert [train.frames[i].frame for i in range(len(train))] == order[:9]
    assert [val.frames[i].frame for i in range(len(val))] == order[9:]
    assert len(all_ds) == 10
    for i in range(len(all_ds)):
        item = all_ds[i]
        exp = expected[item["meta"]["frame"]]
        np.testing.assert_array_equal(_rgb_u8(item), exp["rgb"])  # RGB stays RGB
        np.testing.assert_allclose(_np(item["depth_gt"][0]), exp["depth_gt"], rtol=1e-6)
        np.testing.assert_array_equal(_np(item["mask"][0]), exp["mask"])
        np.testing.assert_array_equal(_np(item["depth"][0]) == 0, exp["mask"])
        np.testing.assert_allclose(_np(item["K"]), exp["K"], rtol=1e-6)


def test_omniverse_disparity_zero_is_invalid(tmp_path: Path) -> None:
    fx.write_omniverse(tmp_path, files=1, folders=1)
    path = next(tmp_path.glob("*/*.h5"))
    import h5py

    with h5py.File(path, "r+") as h5:
        disparity = np.asarray(h5["depth"])
        disparity[0, 0] = 0.0  # 0.01 / 1e-8 = 1e6 m: beyond the range
        disparity[0, 1] = np.nan
        h5["depth"][...] = disparity
    item = open_dataset("omniverse", tmp_path)[0]
    assert item["depth_gt"][0, 0, 0] == 0 and item["depth_gt"][0, 0, 1] == 0


def test_omniverse_opaque_corruption_is_contiguous_and_seeded(tmp_path: Path) -> None:
    expected = fx.write_omniverse(tmp_path, files=2, folders=1)
    plain = open_dataset("omniverse", tmp_path)
    corrupt = open_dataset("omniverse", tmp_path, corrupt_opaque=1.0, seed=5)
    again = open_dataset("omniverse", tmp_path, corrupt_opaque=1.0, seed=5)
    item, base = corrupt[0], plain[0]
    exp = expected[item["meta"]["frame"]]
    diff = (_np(base["depth"][0]) > 0) & (_np(item["depth"][0]) == 0)
    assert torch.equal(item["depth"], again[0]["depth"])
    for obj in exp["opaque"]:
        pixels = np.flatnonzero(obj.reshape(-1))
        zeroed = diff.reshape(-1)[pixels]
        fraction = zeroed.mean()
        assert 0.3 - 1 / pixels.size <= fraction <= 0.7 + 1 / pixels.size
        run = np.flatnonzero(zeroed)
        assert (np.diff(run) == 1).all()  # one contiguous run in raster order
    # nothing outside the opaque objects changes; the floor (whole image) is never touched
    assert not diff[~exp["opaque"].any(0)].any()


# ---------------------------------------------------------------- TransCG


def test_transcg_reads_splits_cameras_scales(tmp_path: Path) -> None:
    expected = fx.write_transcg(tmp_path)
    train = open_dataset("transcg", tmp_path, "train", mask_policy="objects")
    test = open_dataset("transcg", tmp_path, "test", mask_policy="objects")
    assert len(train) == 2 * 2 * 2 and len(test) == 2 * 2
    assert {train.frames[i].extra["scene"] for i in range(len(train))} == {1, 2}
    for ds in (train, test):
        for i in range(len(ds)):
            item = ds[i]
            exp = expected[item["meta"]["frame"]]
            np.testing.assert_array_equal(_rgb_u8(item), exp["rgb"])
            np.testing.assert_array_equal(_np(item["depth"][0]), exp["depth"])
            np.testing.assert_array_equal(_np(item["depth_gt"][0]), exp["depth_gt"])
            np.testing.assert_array_equal(_np(item["mask"][0]), exp["mask"])
            np.testing.assert_allclose(_np(item["K"]), exp["K"], rtol=1e-6)
    l515 = open_dataset("transcg", tmp_path, "test", camera="l515")
    assert len(l515) == 2 and l515[0]["meta"]["camera"] == "l515"
    # L515 files are quarter-millimetres: a depth PNG value of 4000 is 1 m
    raw = cv2.imread(str(tmp_path / "scene3/1/depth2.png"), cv2.IMREAD_UNCHANGED)
    item = next(l515[i] for i in range(2) if l515[i]["meta"]["perspective"] == 1)
    assert item["depth"][0, 10, 10].item() == pytest.approx(raw[10, 10] / 4000.0)


def test_transcg_reference_mask_policy(tmp_path: Path) -> None:
    expected = fx.write_transcg(tmp_path)
    ds = open_dataset("transcg", tmp_path, "train")  # default: the reference rule
    for i in range(len(ds)):
        item = ds[i]
        exp = expected[item["meta"]["frame"]]
        valid = exp["depth_gt"] > 0
        want = valid if exp["type"] == "isolated" else exp["mask"] & valid
        np.testing.assert_array_equal(_np(item["mask"][0]), want)
    assert {ds[i]["meta"]["scene_type"] for i in range(len(ds))} == {"cluttered", "isolated"}


def test_transcg_generator_output_extra_splits_and_resize(tmp_path: Path) -> None:
    size = (320, 240)
    fx.write_transcg(tmp_path, size=size, scenes={1: "cluttered", 2: "cluttered"},
                     splits={"train": [1], "test": [2], "test_known": [2], "test_novel": [2]},
                     perspectives=1)
    known = open_dataset("transcg", tmp_path, "test_known", size=(160, 120), camera="d435")
    item = known[0]
    assert item["rgb"].shape == (3, 120, 160)
    K_stored = np.load(tmp_path / "camera_intrinsics/1-camIntrinsics-D435.npy")
    want = K_stored.copy()
    want[0] *= 0.5
    want[1] *= 0.5
    want[2] = [0, 0, 1]
    np.testing.assert_allclose(_np(item["K"]), want, rtol=1e-6)
    with pytest.raises(InputError, match="available: train, test, test_known, test_novel"):
        open_dataset("transcg", tmp_path, "val")
    assert len(open_dataset("transcg", tmp_path)) == 2 * 2  # None: every scene once



def test_transcg_d435_only_root_opens_with_both_cameras(tmp_path: Path) -> None:
    # what `tode synth` writes: no L515 perspectives and no L515 intrinsics file
    fx.write_transcg(tmp_path, scenes={1: "cluttered"}, splits={"train": [1], "test": []},
                     perspectives=2)
    meta_path = tmp_path / "scene1" / "metadata.json"
    meta = json.loads(meta_path.read_text())
    meta["L515_valid_perspective_list"] = []
    meta_path.write_text(json.dumps(meta))
    (tmp_path / "camera_intrinsics" / "2-camIntrinsics-L515.npy").unlink()
    ds = open_dataset("transcg", tmp_path, "train")
    assert [ds[i]["meta"]["camera"] for i in range(len(ds))] == ["d435", "d435"]
    with pytest.raises(InputError, match="L515"):
        open_dataset("transcg", tmp_path, "train", camera="l515")


# ---------------------------------------------------------------- folder


def test_folder_default_patterns_and_realsense_json(tmp_path: Path) -> None:
    expected = fx.write_folder(tmp_path)
    ds = open_dataset("folder", tmp_path)
    assert [ds[i]["meta"]["frame"] for i in range(len(ds))] == sorted(expected)
    for i in range(len(ds)):
        item = ds[i]
        exp = expected[item["meta"]["frame"]]
        np.testing.assert_array_equal(_rgb_u8(item), exp["rgb"])
        np.testing.assert_array_equal(_np(item["depth"][0]), exp["depth"])
        assert not item["mask"].any() and not item["depth_gt"].any()
        np.testing.assert_allclose(_np(item["K"]), exp["K"])


def test_folder_patterns_scale_gt_mask_and_per_frame_intrinsics(tmp_path: Path) -> None:
    expected = fx.write_folder(tmp_path, rgb_pattern="{id}_Color.png",
                               depth_pattern="{id}_Depth.png", depth_scale=4000.0,
                               intrinsics=None)
    for frame_id, exp in expected.items():
        cv2.imwrite(str(tmp_path / f"{frame_id}_gt.png"),
                    np.round(exp["depth"] * 4000).astype(np.uint16))
        cv2.imwrite(str(tmp_path / f"{frame_id}_mask.png"), exp["mask"].astype(np.uint8))
        np.savetxt(tmp_path / f"{frame_id}_K.txt", exp["K"] * [[2, 1, 2], [1, 2, 2], [1, 1, 1]])
    ds = open_dataset("folder", tmp_path, depth_scale=4000, depth_gt="{id}_gt.png",
                      mask="{id}_mask.png", intrinsics="{id}_K.txt", camera="l515")
    assert len(ds) == 3
    item = ds[0]
    exp = expected[item["meta"]["frame"]]
    np.testing.assert_array_equal(_np(item["depth"][0]), exp["depth"])
    np.testing.assert_array_equal(_np(item["depth_gt"][0]), exp["depth"])
    np.testing.assert_array_equal(_np(item["mask"][0]), exp["mask"])  # a 0/1 mask
    assert item["K"][0, 0].item() == pytest.approx(100.0) and item["meta"]["camera"] == "l515"


@pytest.mark.parametrize("name,text", [
    ("K.yaml", "# camera\nK: [[50, 0, 31.5], [0, 51, 23.5], [0, 0, 1]]  # row-major\n"),
    ("camera.json", json.dumps({"intrinsic_matrix": [50, 0, 0, 0, 51, 0, 31.5, 23.5, 1],
                                "width": 64, "height": 48})),  # Open3D, column-major
    ("intrinsics.txt", "50 51 31.5 23.5\n"),
])
def test_intrinsics_formats(tmp_path: Path, name: str, text: str) -> None:
    (tmp_path / name).write_text(text)
    K, _ = read_intrinsics(tmp_path / name)
    np.testing.assert_allclose(K, [[50, 0, 31.5], [0, 51, 23.5], [0, 0, 1]])


# ---------------------------------------------------------------- common options


def test_size_resizes_nearest_and_scales_K(tmp_path: Path) -> None:
    expected = fx.write_transcg(tmp_path, scenes={1: "cluttered"}, splits={"train": [1]},
                                perspectives=1)
    native = open_dataset("transcg", tmp_path, camera="d435", mask_policy="objects")[0]
    small = open_dataset("transcg", tmp_path, camera="d435", mask_policy="objects",
                         size=(32, 16))[0]
    exp = expected[native["meta"]["frame"]]
    rows = np.floor(np.arange(16) * 48 / 16).astype(int)
    cols = np.floor(np.arange(32) * 64 / 32).astype(int)
    np.testing.assert_array_equal(_np(small["depth"][0]), exp["depth"][np.ix_(rows, cols)])
    np.testing.assert_array_equal(_np(small["mask"][0]), exp["mask"][np.ix_(rows, cols)])
    area = exp["rgb"].astype(np.float64).reshape(16, 3, 32, 2, 3).mean(axis=(1, 3))
    np.testing.assert_allclose(small["rgb"].permute(1, 2, 0).numpy() * 255, area, atol=0.51)
    K = exp["K"]
    np.testing.assert_allclose(_np(small["K"]), [[K[0, 0] / 2, 0, K[0, 2] / 2],
                                                [0, K[1, 1] / 3, K[1, 2] / 3], [0, 0, 1]],
                               rtol=1e-6)


def test_depth_range_zeroes_out_of_range(tmp_path: Path) -> None:
    expected = fx.write_transcg(tmp_path, scenes={1: "cluttered"}, splits={"train": [1]},
                                perspectives=1)
    item = open_dataset("transcg", tmp_path, camera="d435", depth_range=(0.8, 1.2),
                        mask_policy="objects")[0]
    exp = expected[item["meta"]["frame"]]
    for key in ("depth", "depth_gt"):
        keep = (exp[key] >= 0.8) & (exp[key] <= 1.2)
        np.testing.assert_array_equal(_np(item[key][0]), np.where(keep, exp[key], 0))


def test_collate_stacks_and_keeps_meta(tmp_path: Path) -> None:
    fx.write_folder(tmp_path)
    ds = open_dataset("folder", tmp_path)
    batch = collate([ds[0], ds[1]])
    assert batch["rgb"].shape == (2, 3, 48, 64) and batch["mask"].dtype == torch.bool
    assert batch["K"].shape == (2, 3, 3)
    assert [m["frame"] for m in batch["meta"]] == ["000000", "000001"]
    other = dict(ds[2])
    other["depth"] = other["depth"][:, :10]
    with pytest.raises(ValueError, match="different shapes"):
        collate([ds[0], other])


# ---------------------------------------------------------------- bad input


def test_missing_and_empty_root_and_unknown_names(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        open_dataset("transcg", tmp_path / "nope")
    (tmp_path / "empty").mkdir()
    with pytest.raises(InputError, match="empty"):
        open_dataset("transcg", tmp_path / "empty")
    fx.write_folder(tmp_path / "f")
    with pytest.raises(InputError, match="unknown dataset kind"):
        open_dataset("kitti", tmp_path / "f")
    with pytest.raises(InputError, match=r"unknown option\(s\) colour"):
        open_dataset("folder", tmp_path / "f", colour="x")
    assert "depth_scale" in kind_options("folder") and "size" in kind_options("transcg")


def test_missing_file_is_named(tmp_path: Path) -> None:
    fx.write_transcg(tmp_path)
    (tmp_path / "scene1/0/depth1-gt.png").unlink()
    ds = open_dataset("transcg", tmp_path, "train", camera="d435")
    with pytest.raises(InputError, match=r"scene1/0/depth1-gt.png: file is missing"):
        ds[0]


def test_uint8_depth_png_is_rejected(tmp_path: Path) -> None:
    fx.write_transcg(tmp_path)
    cv2.imwrite(str(tmp_path / "scene1/0/depth1.png"), np.zeros((48, 64), np.uint8))
    ds = open_dataset("transcg", tmp_path, "train", camera="d435")
    with pytest.raises(InputError, match=r"depth1.png: depth PNG is uint8, expected uint16"):
        ds[0]


def test_exr_without_depth_channel(tmp_path: Path) -> None:
    path = tmp_path / "x.exr"
    fx.write_exr(path, np.ones((4, 5), np.float32), layout="Y")
    np.testing.assert_array_equal(read_exr_depth(path), np.ones((4, 5)))
    import OpenEXR

    half = np.ones((4, 5), np.float16)
    OpenEXR.File({"type": OpenEXR.scanlineimage}, {"N.x": half, "N.y": half}).write(str(path))
    with pytest.raises(InputError, match=r"x.exr: no depth channel in the EXR \(channels: N.x"):
        read_exr_depth(path)
    path.write_bytes(b"not an exr")
    with pytest.raises(InputError, match=r"x\.exr: cannot read the OpenEXR file"):
        read_exr_depth(path)


def test_frame_of_mixed_sizes_is_named(tmp_path: Path) -> None:
    fx.write_cleargrasp_real(tmp_path, cameras=("d435",))
    cv2.imwrite(str(tmp_path / "d435/000000000-mask.png"), np.zeros((10, 12), np.uint8))
    ds = open_dataset("cleargrasp-real", tmp_path)
    with pytest.raises(InputError, match=r"000000000-mask.png: image is 12x10 but the colour"):
        ds[0]


def test_bad_intrinsics_are_named(tmp_path: Path) -> None:
    fx.write_cleargrasp_real(tmp_path, cameras=("d435",))
    (tmp_path / "d435/camera_intrinsics.yaml").write_text("fx: 921\nfy: [oops\n")
    with pytest.raises(InputError, match=r"camera_intrinsics\.yaml: cannot parse"):
        open_dataset("cleargrasp-real", tmp_path)
    (tmp_path / "d435/camera_intrinsics.yaml").write_text("# no focal\ncx: 3\n")
    with pytest.raises(InputError, match=r"camera_intrinsics\.yaml: intrinsics need fx"):
        open_dataset("cleargrasp-real", tmp_path)
    np.save(tmp_path / "K.npy", np.ones((2, 2)))
    with pytest.raises(InputError,
                       match=r"K\.npy: intrinsics \.npy has shape \(2, 2\), expected \(3, 3\)"):
        read_intrinsics(tmp_path / "K.npy")


def test_skip_logs_counts_and_never_returns_garbage(tmp_path: Path,
                                                    caplog: pytest.LogCaptureFixture) -> None:
    fx.write_transcg(tmp_path)
    (tmp_path / "scene1/0/rgb1.png").write_bytes(b"broken")
    ds = open_dataset("transcg", tmp_path, "train", camera="d435", on_error="skip")
    bad = next(i for i in range(len(ds)) if ds.frames[i].frame == "scene1/0/1")
    with caplog.at_level(logging.WARNING, logger="tode.data"):
        item = ds[bad]
    assert item["meta"]["frame"] != "scene1/0/1"  # the next good frame instead
    assert len(ds.skipped) == 1 and "rgb1.png: cannot decode" in ds.skipped[0][1]
    assert "skipping frame" in caplog.text and "1 skipped" in caplog.text
    items = [ds[i] for i in range(len(ds))]
    assert all(it["meta"]["frame"] != "scene1/0/1" for it in items)
    assert len(ds.skipped) == 1  # a known bad frame is not retried or counted twice


@pytest.mark.parametrize("flag", [cv2.IMREAD_UNCHANGED, cv2.IMREAD_COLOR])
def test_fast_png_decoding_gives_opencvs_pixels(tmp_path: Path, flag: int) -> None:
    from PIL import Image

    from tode.data.io import _imread

    rng = np.random.default_rng(0)
    images = {"g16": rng.integers(0, 65535, (7, 9)).astype(np.uint16),
              "g8": rng.integers(0, 255, (7, 9)).astype(np.uint8),
              "rgb": rng.integers(0, 255, (7, 9, 3)).astype(np.uint8),
              "rgba": rng.integers(0, 255, (7, 9, 4)).astype(np.uint8),
              "rgb16": rng.integers(0, 65535, (7, 9, 3)).astype(np.uint16)}
    for name, image in images.items():
        cv2.imwrite(str(tmp_path / f"{name}.png"), image)
    Image.fromarray(images["rgb"]).convert("P").save(tmp_path / "palette.png")
    for path in sorted(tmp_path.glob("*.png")):
        ours, theirs = _imread(path, flag), cv2.imread(str(path), flag)
        assert ours.dtype == theirs.dtype and ours.shape == theirs.shape, path.name
        np.testing.assert_array_equal(ours, theirs, err_msg=path.name)
        if theirs.ndim == 3 and theirs.shape[2] == 3:  # RGB order asked of either decoder
            np.testing.assert_array_equal(_imread(path, flag, rgb=True), theirs[..., ::-1],
                                          err_msg=path.name)
    corrupt = tmp_path / "corrupt.png"
    corrupt.write_bytes((tmp_path / "rgb.png").read_bytes()[:40])
    assert _imread(corrupt, flag) is None
    for name in images:  # one flipped byte in the compressed rows: rejected, as by OpenCV
        data = bytearray((tmp_path / f"{name}.png").read_bytes())
        data[len(data) // 2] ^= 0xFF
        corrupt.write_bytes(bytes(data))
        assert cv2.imread(str(corrupt), flag) is None, name
        assert _imread(corrupt, flag) is None, name


def test_corrupt_images_raise_without_native_messages(tmp_path: Path, capfd) -> None:
    """OpenCV's and libpng's own lines (written to fd 2, which capfd sees) are silenced:
    the InputError naming the file is the only message."""
    from tode.data.io import read_depth_png, read_rgb

    good = tmp_path / "good.png"
    cv2.imwrite(str(good), np.random.default_rng(0).integers(0, 255, (16, 16, 3), np.uint8))
    data = bytearray(good.read_bytes())
    data[len(data) // 2] ^= 0xFF
    flipped, bare = tmp_path / "flipped.png", tmp_path / "bare.png"
    flipped.write_bytes(bytes(data))
    bare.write_bytes(bytes(data[:8]))
    capfd.readouterr()
    for path in (flipped, bare):
        for read in (read_rgb, lambda p: read_depth_png(p, 1000.0)):
            with pytest.raises(InputError, match=path.name):
                read(path)
    assert capfd.readouterr().err == ""
    print("still here", file=sys.stderr)  # stderr is restored afterwards
    assert capfd.readouterr().err == "still here\n"


def _png_with_filters(image: np.ndarray, filters: list[int]) -> bytes:
    """A PNG of a (H, W) uint16 or (H, W, 3) uint8 image whose row r uses filter
    ``filters[r]``, filtered here straight from the PNG spec (9.2), pixel by pixel."""
    import struct
    import zlib

    height, width = image.shape[:2]
    grey16 = image.dtype == np.uint16
    rows = (image.astype(">u2").view(np.uint8) if grey16 else image).reshape(height, -1)
    bpp = 2 if grey16 else 3
    rows = rows.astype(int)
    out = bytearray()
    for r in range(height):
        out.append(filters[r])
        for i in range(rows.shape[1]):
            left = rows[r, i - bpp] if i >= bpp else 0
            up = rows[r - 1, i] if r else 0
            up_left = rows[r - 1, i - bpp] if r and i >= bpp else 0
            guess = left + up - up_left
            paeth = min((abs(guess - left), 0, left), (abs(guess - up), 1, up),
                        (abs(guess - up_left), 2, up_left))[2]
            predictor = [0, left, up, (left + up) // 2, paeth][filters[r]]
            out.append((rows[r, i] - predictor) % 256)

    def chunk(kind: bytes, body: bytes) -> bytes:
        return (struct.pack(">I", len(body)) + kind + body
                + struct.pack(">I", zlib.crc32(body, zlib.crc32(kind))))

    ihdr = struct.pack(">IIBBBBB", width, height, 16 if grey16 else 8, 0 if grey16 else 2,
                       0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(bytes(out))) + chunk(b"IEND", b""))


@pytest.mark.parametrize("filters", [[0] * 6, [1] * 6, [2] * 6, [2, 1, 0, 2, 2, 1],
                                     [1, 3, 4, 2, 0, 4]])
def test_png_row_filters_are_undone_exactly(tmp_path: Path, filters: list[int]) -> None:
    from tode.data.io import _imread
    from tode.data.png import decode_png

    rng = np.random.default_rng(sum(filters))
    images = {"depth": rng.integers(0, 65535, (6, 5)).astype(np.uint16),
              "colour": rng.integers(0, 255, (6, 5, 3)).astype(np.uint8)}
    for name, image in images.items():
        data = _png_with_filters(image, filters)
        path = tmp_path / f"{name}.png"
        path.write_bytes(data)
        ours = decode_png(data, cv2.IMREAD_UNCHANGED)
        assert ours is not None and ours.dtype == image.dtype, name
        expected_bgr = image if image.ndim == 2 else image[..., ::-1]
        np.testing.assert_array_equal(ours, expected_bgr, err_msg=name)
        np.testing.assert_array_equal(cv2.imread(str(path), cv2.IMREAD_UNCHANGED),
                                      expected_bgr, err_msg=name)
        if image.ndim == 3:
            np.testing.assert_array_equal(_imread(path, cv2.IMREAD_COLOR, rgb=True), image)
        broken = bytearray(data)
        broken[len(data) // 2] ^= 0xFF  # a flipped byte inside the compressed rows
        assert decode_png(bytes(broken), cv2.IMREAD_UNCHANGED) is None, name
