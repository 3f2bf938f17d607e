"""Mixed training sets and ``tode data check``."""

from __future__ import annotations

import sys
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).parent))
import data_fixtures as fx

from tode.cli import main as tode_main
from tode.cli_args import parse_dataset_spec
from tode.data import MixedDataset, open_dataset


def test_mixed_sampler_follows_dataset_weights(tmp_path: Path) -> None:
    fx.write_folder(tmp_path / "a", frames=2)
    fx.write_folder(tmp_path / "b", frames=6, seed=9)
    a, b = open_dataset("folder", tmp_path / "a"), open_dataset("folder", tmp_path / "b")
    mixed = MixedDataset([a, b], weights=[3, 1], seed=1)
    assert len(mixed) == 8
    # each dataset's frames share its weight: a's 2 frames 3/4, b's 6 frames 1/4
    np.testing.assert_allclose(mixed.frame_weights().numpy(), [3 / 8] * 2 + [1 / 24] * 6)
    draws = np.array(list(mixed.sampler(num_samples=4000)))
    assert (draws < 2).mean() == pytest.approx(0.75, abs=0.03)
    assert list(mixed.sampler(num_samples=50)) == list(mixed.sampler(num_samples=50))
    assert list(mixed.sampler(50, epoch=1)) != list(mixed.sampler(50, epoch=0))
    assert mixed[2]["meta"]["source"] == b[0]["meta"]["source"]
    mixed.set_epoch(4)
    assert a.epoch == b.epoch == 4
    with pytest.raises(ValueError, match="2 datasets but 1 weights"):
        MixedDataset([a, b], weights=[1])


def test_parse_dataset_spec(tmp_path: Path) -> None:
    assert parse_dataset_spec("transcg:/data/t:test") == ("transcg", Path("/data/t"), "test")
    assert parse_dataset_spec("folder:/data/caps") == ("folder", Path("/data/caps"), None)
    assert parse_dataset_spec("omniverse:rel/dir") == ("omniverse", Path("rel/dir"), None)


def test_check_clean_dataset(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    fx.write_transcg(tmp_path)
    code = tode_main(["data", "check", "--dataset", f"transcg:{tmp_path}", "--no-progress"])
    out = capsys.readouterr().out
    assert code == 0, out
    assert "split train: 8 frames (d435 4, l515 4)" in out
    assert "split test: 4 frames (d435 2, l515 2)" in out
    assert "frames read: 12, problems: 0" in out
    # items carry K as float32: the report rounds those values
    fx_, fy_, cx_, cy_ = (round(float(np.float32(v)), 3) for v in (
        927.17 * 64 / 1280, 927.37 * 48 / 720, 651.32 * 64 / 1280, 349.62 * 48 / 720))
    assert f"d435 64x48: fx {fx_:g} fy {fy_:g} cx {cx_:g} cy {cy_:g} (6 frames)" in out
    assert "result: clean" in out


def test_check_names_missing_and_broken_files(tmp_path: Path,
                                              capsys: pytest.CaptureFixture) -> None:
    fx.write_transcg(tmp_path)
    (tmp_path / "scene3/0/depth2-gt.png").unlink()
    (tmp_path / "scene1/1/rgb1.png").write_bytes(b"garbage")
    code = tode_main(["data", "check", "--dataset", f"transcg:{tmp_path}:test", "--no-progress"])
    out = capsys.readouterr().out
    assert code == 2
    assert "frames read: 3, problems: 1" in out
    assert f"{tmp_path}/scene3/0/depth2-gt.png: file is missing" in out
    code = tode_main(["data", "check", "--dataset", f"transcg:{tmp_path}", "--no-progress",
                      "--dataset-option", "camera=d435"])
    out = capsys.readouterr().out
    assert code == 2 and "rgb1.png: cannot decode the colour image" in out
    assert "split train: 4 frames (d435 4)" in out


def test_check_bad_spec_and_empty_root(tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    assert tode_main(["data", "check", "--dataset", f"kitti:{tmp_path}"]) == 2
    assert "unknown dataset kind 'kitti'" in capsys.readouterr().err
    assert tode_main(["data", "check", "--dataset", f"folder:{tmp_path}", "--no-progress"]) == 2
    assert "dataset root is missing or empty" in capsys.readouterr().out


def test_check_reads_the_splits_the_registry_gives(tmp_path: Path,
                                                   monkeypatch: pytest.MonkeyPatch,
                                                   capsys: pytest.CaptureFixture) -> None:
    from tode.data import KINDS, TransCG, kinds

    fx.write_transcg(tmp_path)
    assert KINDS["transcg"] is TransCG
    monkeypatch.setitem(kinds._REGISTRY, "mine", kinds.DatasetKind(
        "mine", "tode.data.transcg:TransCG", splits=lambda root: ["test"]))
    assert tode_main(["data", "check", "--dataset", f"mine:{tmp_path}", "--no-progress"]) == 0
    out = capsys.readouterr().out
    assert "split test: 4 frames" in out and "split train" not in out
    assert open_dataset("mine", tmp_path, "test").kind == "transcg"
    with pytest.raises(ValueError, match="already registered"):
        kinds.register_kind("transcg", TransCG)
