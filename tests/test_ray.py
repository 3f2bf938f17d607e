"""``--executor ray`` (tode.scale) on a local Ray session of 2 CPUs: a tiny ``tode synth``
and a tiny ``tode complete --folder`` write, byte for byte, the files of the local run on
this machine, the model loaded once per actor in the mode the driver pinned."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
from data_fixtures import write_random_pairs

ray = pytest.importorskip("ray", reason="Ray is not installed (pip install 'tode[ray]')")

from tode.cli import main as tode_main  # noqa: E402 - after the skip
from tode.cli_args import EXIT_BAD_INPUT, EXIT_OK  # noqa: E402
from tode.data.preprocess import Preprocessing  # noqa: E402
from tode.deploy.outputs import LOCK_NAME  # noqa: E402
from tode.models import build_model, save_checkpoint  # noqa: E402

#: the local Ray session's CPUs (two actors)
RAY_CPUS = 2
SYNTH = ["--total-frames", "4", "--size", "48x36", "--spp", "2", "--seed", "5",
         "--views", "2", "--no-progress"]
NET_SIZE = (64, 48)
CAPTURE_W, CAPTURE_H = 57, 43
CAPTURES = 4


@pytest.fixture(scope="module", autouse=True)
def session() -> object:
    """One local Ray session for the module, shut down after it."""
    ray.init(num_cpus=RAY_CPUS, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


@pytest.fixture
def ray_calls(monkeypatch) -> list[tuple]:
    """The (setup, setup_args, items) of every :func:`tode.scale.ray_map` call, which
    then runs as it would."""
    from tode import scale
    from tode.synth import dataset

    calls: list[tuple] = []
    real = scale.ray_map

    def spy(setup, setup_args, items, **options):
        calls.append((setup, setup_args, list(items)))
        return real(setup, setup_args, items, **options)

    monkeypatch.setattr(dataset, "ray_map", spy)
    monkeypatch.setattr(scale, "ray_map", spy)
    return calls


def _files(folder: Path) -> dict[str, bytes]:
    """Every file under ``folder`` by relative path, but the record's empty lock file."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*"))
            if p.is_file() and p.name != LOCK_NAME}


def test_synth_on_ray_writes_the_local_runs_bytes(tmp_path, capsys, ray_calls) -> None:
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    assert tode_main(["synth", "--out", str(local), *SYNTH]) == EXIT_OK
    assert tode_main(["synth", "--out", str(on_ray), *SYNTH, "--executor", "ray"]) == EXIT_OK
    assert "rendered 4 frames" in capsys.readouterr().out
    assert len(ray_calls) == 1 and len(ray_calls[0][2]) == 2  # two scenes, on Ray
    expected = _files(local)
    assert sum(name.endswith("rgb1.png") for name in expected) == 4
    assert _files(on_ray) == expected


def test_complete_on_ray_writes_the_local_runs_bytes_in_the_pinned_mode(tmp_path, capsys,
                                                                        ray_calls) -> None:
    from tode.deploy.modes import default_choice

    torch.manual_seed(0)
    checkpoint = tmp_path / "tiny.safetensors"
    save_checkpoint(build_model("tode").eval(), checkpoint,
                    Preprocessing(size=NET_SIZE, depth_range=(0.1, 5.0)))
    folder = write_random_pairs(tmp_path / "in", CAPTURES, (CAPTURE_W, CAPTURE_H))
    common = ["complete", "--checkpoint", str(checkpoint), "--folder", str(folder), "--npy"]
    local, on_ray = tmp_path / "local", tmp_path / "ray"
    assert tode_main([*common, "--out", str(local)]) == EXIT_OK
    local_err = capsys.readouterr().err
    assert tode_main([*common, "--out", str(on_ray), "--executor", "ray"]) == EXIT_OK
    out, err = capsys.readouterr()
    assert f"completed {CAPTURES} frame(s)" in out
    mode_line = next(line for line in local_err.splitlines() if " mode " in line)
    assert mode_line in err  # the driver chose, and says, the same mode
    (_, (spec, _), frames), = ray_calls
    assert len(frames) == CAPTURES  # every frame went to the actors, in the mode pinned
    assert spec.mode == default_choice(checkpoint=checkpoint).mode.name
    expected = _files(local)
    assert sum(name.endswith("_depth.npy") for name in expected) == CAPTURES
    assert _files(on_ray) == expected
    # --rerun is one process's log
    code = tode_main([*common, "--out", str(tmp_path / "r"), "--executor", "ray",
                      "--rerun", str(tmp_path / "x.rrd")])
    assert code == EXIT_BAD_INPUT and "--rerun" in capsys.readouterr().err
