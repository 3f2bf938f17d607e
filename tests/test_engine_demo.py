"""`tode demo --quick` end to end: render (cached), train, evaluate, report, PLY, weights."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from tode.engine import cli_demo, demo
from tode.geometry import read_ply
from tode.metrics import METRIC_KEYS
from tode.models import load_checkpoint

CONFIGS = Path(__file__).resolve().parents[1] / "configs"


@pytest.mark.slow
def test_quick_demo_writes_everything_and_reuses_its_render(
        tmp_path: Path, capsys: pytest.CaptureFixture) -> None:
    out, data = tmp_path / "demo-output", tmp_path / "data"
    assert cli_demo.main(["--quick", "--out", str(out), "--data-dir", str(data),
                      "--no-progress"]) == 0
    printed = capsys.readouterr().out
    assert "[4/4]" in printed and "protocol transcg" in printed
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["protocol"] == "transcg" and doc["split"] == "test_novel"
    assert set(doc["methods"]) == {"tode", "tode@raw-pixels", "raw", "inpaint"}
    for summary in doc["methods"].values():
        assert {*METRIC_KEYS, "frames", "empty_frames"} <= set(summary)
        assert summary["frames"] + summary["empty_frames"] == 2  # one novel scene x 2 views
    assert 0 <= doc["methods"]["raw"]["coverage"] <= 100
    assert "tode" in (out / "metrics.txt").read_text()
    assert (out / "report.html").is_file() and list((out / "panels").glob("*.png"))
    points, colors = read_ply(out / "completed_frame.ply")
    assert points.shape[1] == 3 and colors is not None and len(colors) == len(points) > 0
    assert np.isfinite(points).all()
    model = load_checkpoint(out / "tode-demo.safetensors")
    assert model.preprocessing.size == (64, 48)
    # the rendered set is cached: a second render of the same budget reuses every frame
    again = demo.render_set(data, demo.QUICK, 0, progress=False)
    assert again["frames_rendered"] == 0 and again["frames_skipped"] == demo.QUICK.frames


def test_demo_config_matches_the_shipped_cpu_config(tmp_path: Path) -> None:
    from tode.engine.config import load_config

    ours = demo.demo_config(demo.FULL, tmp_path)
    shipped = load_config(CONFIGS / "cpu_small.yaml")
    assert ours.data == shipped.data and ours.optim == shipped.optim
    assert ours.schedule == shipped.schedule and ours.model == shipped.model
    assert ours.loss == shipped.loss
    assert ours.trainer.epochs == shipped.trainer.epochs


def test_the_rendered_set_is_cached_where_tode_keeps_its_cache(
        tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.delenv("TODE_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    name = demo.cache_dir(demo.QUICK, 0).name
    assert demo.cache_dir(demo.QUICK, 0) == tmp_path / "xdg" / "tode" / name
    assert name.startswith("demo-") and demo.cache_dir(demo.QUICK, 1).name != name
    monkeypatch.setenv("TODE_CACHE_DIR", str(tmp_path / "own"))
    assert demo.cache_dir(demo.QUICK, 0) == tmp_path / "own" / name
    monkeypatch.delenv("TODE_CACHE_DIR")
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert demo.cache_dir(demo.QUICK, 0) == tmp_path / "home" / ".cache" / "tode" / name
