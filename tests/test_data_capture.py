"""Users' captures, read the one way ``tode complete`` and the ``folder`` kind share:
pairing (tode.data.folder.find_pairs), depth decoding (tode.data.io.read_depth_file) and
intrinsics fitting (tode.data.folder.fit_intrinsics)."""

import json
from pathlib import Path

import cv2
import data_fixtures as fx
import numpy as np
import pytest

from tode.data import open_dataset
from tode.data.folder import find_pairs, fit_intrinsics, read_capture
from tode.data.io import read_depth_file
from tode.errors import InputError

K = np.array([[50.0, 0, 31.5], [0, 51.0, 23.5], [0, 0, 1]])


def test_pairing_takes_the_first_pattern_that_pairs_and_lists_the_unpaired(
        tmp_path: Path) -> None:
    fx.write_folder(tmp_path, rgb_pattern="{id}_Color.png", depth_pattern="{id}_Depth.png")
    # colour files under color/ without depth partners: the first default pattern matches
    # colour files but pairs nothing, so the RealSense pattern wins
    fx.write_rgb(tmp_path / "color" / "x.png", np.zeros((48, 64, 3), np.uint8))
    fx.write_rgb(tmp_path / "000009_Color.png", np.zeros((48, 64, 3), np.uint8))
    pairs = find_pairs(tmp_path)
    assert (pairs.rgb_pattern, pairs.depth_pattern) == ("{id}_Color.png", "{id}_Depth.png")
    assert pairs.ids == ["000000", "000001", "000002"] and pairs.unpaired == ["000009"]
    ds = open_dataset("folder", tmp_path)
    assert len(ds) == 3 and ds.unpaired == ["000009"]
    with pytest.raises(InputError, match="no colour/depth pairs found"):
        find_pairs(tmp_path, "{id}_left.png", "{id}_Depth.png")
    with pytest.raises(InputError, match="give both"):
        find_pairs(tmp_path, "{id}_Color.png")
    with pytest.raises(InputError, match="folder not found"):
        find_pairs(tmp_path / "nope")


def test_depth_decoding_refusals_and_options(tmp_path: Path) -> None:
    metres = np.full((6, 7), 0.8, np.float32)
    metres[0, 0] = np.nan
    np.save(tmp_path / "nan.npy", metres)
    with pytest.raises(InputError, match=r"nan\.npy: 1 NaN/inf depth values"):
        read_depth_file(tmp_path / "nan.npy")
    depth, scale = read_depth_file(tmp_path / "nan.npy", nonfinite="missing")
    assert depth[0, 0] == 0 and depth[1, 1] == pytest.approx(0.8) and scale == 1000.0
    # float depth is metres: a depth scale only sets the scale of the written uint16 output
    depth, scale = read_depth_file(tmp_path / "nan.npy", 4000.0, "missing")
    assert depth[1, 1] == pytest.approx(0.8) and scale == 4000.0
    cv2.imwrite(str(tmp_path / "d8.png"), np.full((6, 7), 80, np.uint8))
    with pytest.raises(InputError, match=r"d8\.png: 8-bit depth needs an explicit depth scale"):
        read_depth_file(tmp_path / "d8.png")
    depth, _ = read_depth_file(tmp_path / "d8.png", 100.0)
    assert depth[0, 0] == pytest.approx(0.8)
    cv2.imwrite(str(tmp_path / "d16.tif"), np.full((6, 7), 3200, np.uint16))
    depth, _ = read_depth_file(tmp_path / "d16.tif", 4000.0)
    assert depth[0, 0] == pytest.approx(0.8)
    (tmp_path / "d.bmp").write_bytes(b"BM")
    with pytest.raises(InputError, match=r"d\.bmp: unknown depth format"):
        read_depth_file(tmp_path / "d.bmp")
    with pytest.raises(InputError, match="depth scale must be a positive number"):
        read_depth_file(tmp_path / "d16.tif", -1.0)
    exr = metres.copy()
    exr[0, 0] = np.inf
    fx.write_exr(tmp_path / "inf.exr", exr, layout="Z")
    with pytest.raises(InputError, match=r"inf\.exr: 1 NaN/inf"):
        read_depth_file(tmp_path / "inf.exr")


def test_folder_kind_options_nonfinite_and_depth_scale(tmp_path: Path) -> None:
    expected = fx.write_folder(tmp_path, frames=1)
    depth = expected["000000"]["depth"].copy()
    depth[2, 3] = np.nan
    (tmp_path / "metres").mkdir()
    np.save(tmp_path / "metres" / "000000.npy", depth)
    item = open_dataset("folder", tmp_path, depth="metres/{id}.npy", rgb="color/{id}.png")[0]
    assert item["depth"][0, 2, 3] == 0  # the kind's default: NaN is a hole
    strict = open_dataset("folder", tmp_path, depth="metres/{id}.npy", rgb="color/{id}.png",
                          nonfinite="error")
    with pytest.raises(InputError, match=r"000000\.npy: 1 NaN/inf"):
        strict[0]
    with pytest.raises(InputError, match="nonfinite must be one of error, missing"):
        open_dataset("folder", tmp_path, nonfinite="zero")


def test_intrinsics_are_fitted_to_the_images_or_refused(tmp_path: Path) -> None:
    np.testing.assert_array_equal(fit_intrinsics((K, None), (64, 48), "K.json"), K)
    np.testing.assert_array_equal(fit_intrinsics((K, (64, 48)), (64, 48), "K.json"), K)
    doubled = fit_intrinsics((K, (64, 48)), (128, 96), "K.json")
    np.testing.assert_allclose(doubled[:2, :2], K[:2, :2] * 2)
    with pytest.raises(InputError, match=r"K\.json: intrinsics are for 64x48, the images are "
                                         r"64x64 \(another aspect ratio\)"):
        fit_intrinsics((K, (64, 48)), (64, 64), "K.json")
    fx.write_folder(tmp_path, frames=1)
    (tmp_path / "intrinsics.json").write_text(json.dumps(
        {"fx": 50.0, "fy": 51.0, "ppx": 31.5, "ppy": 23.5, "width": 64, "height": 64}))
    ds = open_dataset("folder", tmp_path)  # the kind now refuses it too
    with pytest.raises(InputError, match="another aspect ratio"):
        ds[0]


def test_read_capture_names_the_file_of_a_size_mismatch(tmp_path: Path) -> None:
    expected = fx.write_folder(tmp_path, frames=1)
    rgb, depth = tmp_path / "color" / "000000.png", tmp_path / "depth" / "000000.png"
    cv2.imwrite(str(tmp_path / "mask.png"), np.ones((10, 10), np.uint8))
    capture = read_capture(rgb, depth, None, (K, (64, 48)), "intrinsics.json")
    np.testing.assert_array_equal(capture.depth, expected["000000"]["depth"])
    assert capture.mask is None and capture.depth_scale == 1000.0
    np.testing.assert_array_equal(capture.K, K)
    with pytest.raises(InputError, match=r"mask\.png: mask is 10x10 but the images are 64x48"):
        read_capture(rgb, depth, tmp_path / "mask.png")


def test_a_folder_has_masks_only_with_a_mask_pattern(tmp_path: Path) -> None:
    expected = fx.write_folder(tmp_path, frames=1)
    (tmp_path / "mask").mkdir()
    mask = expected["000000"]["mask"]
    cv2.imwrite(str(tmp_path / "mask" / "000000.png"), mask.astype(np.uint8) * 255)
    assert not open_dataset("folder", tmp_path).has_masks
    with_masks = open_dataset("folder", tmp_path, mask="mask/{id}.png")
    assert with_masks.has_masks
    assert np.array_equal(with_masks[0]["mask"][0].numpy(), mask)
