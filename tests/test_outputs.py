"""Nothing the user has is overwritten (tode.deploy.outputs): an output that is an input
(the same path, a link to it, the same name but for letter case) is refused before the
model loads; ``--out`` equal to the input folder works where no name collides; frames
written before with the same settings are skipped; other settings need ``--overwrite``,
which replaces only tode's own unchanged files; a file tode did not write is never
replaced. ``tode live --out`` follows the same record."""

from __future__ import annotations

import json
import os
from pathlib import Path

import cv2
import numpy as np
import pytest

from tode.cli import main as tode_main
from tode.cli_args import EXIT_BAD_INPUT, EXIT_OK
from tode.deploy.outputs import MANIFEST_NAME, OutputRecord, check_inputs_kept, collides
from tode.errors import InputError

W, H = 48, 36


def _pair(folder: Path, rgb_name: str, depth_name: str, seed: int = 0) -> tuple[Path, Path]:
    rng = np.random.default_rng(seed)
    folder.mkdir(parents=True, exist_ok=True)
    rgb, depth = folder / rgb_name, folder / depth_name
    rgb.parent.mkdir(parents=True, exist_ok=True)
    depth.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(rgb), rng.integers(0, 256, (H, W, 3), dtype=np.uint8))
    cv2.imwrite(str(depth), rng.integers(400, 1200, (H, W)).astype(np.uint16))
    return rgb, depth


def _run(capsys, *argv: object) -> tuple[int, str, str]:
    code = tode_main(["complete", *(str(a) for a in argv)])
    out, err = capsys.readouterr()
    return code, out, err


def _contents(folder: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def test_a_folder_completed_into_itself_never_overwrites_its_depth(tmp_path, capsys,
                                                                   network) -> None:
    """RealSense Viewer names ({id}_Color.png, {id}_Depth.png): the output {id}_depth.png
    is the input's name but for letter case; the folder reader's {id}_color.png +
    {id}_depth.png: the very same name. Both refused in one line, nothing written."""
    for rgb_name, depth_name in (("0_Color.png", "0_Depth.png"), ("0_color.png", "0_depth.png")):
        folder = tmp_path / rgb_name.split(".")[0]
        _pair(folder, rgb_name, depth_name)
        before = _contents(folder)
        code, _, err = _run(capsys, "--folder", folder, "--out", folder)
        assert code == EXIT_BAD_INPUT
        assert err.count("\n") == 1 and "would overwrite the input" in err, err
        assert str(folder / depth_name) in err
        assert _contents(folder) == before and network.frames == 0


def test_a_pair_into_its_own_folder_is_refused(tmp_path, capsys, network) -> None:
    rgb, depth = _pair(tmp_path, "x_color.png", "x_depth.png")
    code, _, err = _run(capsys, "--rgb", rgb, "--depth", depth, "--out", tmp_path)
    assert code == EXIT_BAD_INPUT and f"{depth}" in err and err.count("\n") == 1
    assert network.frames == 0


def test_out_equal_to_the_input_folder_works_where_no_name_collides(tmp_path, capsys,
                                                                     network) -> None:
    _pair(tmp_path, "color/7.png", "depth/7.png")
    before = _contents(tmp_path)
    code, _, err = _run(capsys, "--folder", tmp_path, "--out", tmp_path, "--no-viz")
    assert code == EXIT_OK, err
    after = _contents(tmp_path)
    assert {k: after[k] for k in before} == before  # the inputs as they were
    assert set(after) - set(before) == {"7_depth.png", MANIFEST_NAME}


def test_an_output_reached_through_a_link_is_refused(tmp_path, capsys, network) -> None:
    rgb, depth = _pair(tmp_path / "in", "x_color.png", "x_depth.png")
    link = tmp_path / "link"
    link.symlink_to(tmp_path / "in", target_is_directory=True)
    code, _, err = _run(capsys, "--rgb", rgb, "--depth", depth, "--out", link)
    assert code == EXIT_BAD_INPUT and "would overwrite the input" in err
    hard = tmp_path / "hard"
    hard.mkdir()
    os.link(depth, hard / "x_depth.png")
    assert collides(hard / "x_depth.png", depth)
    with pytest.raises(InputError, match="would overwrite the input"):
        check_inputs_kept([depth], [hard / "x_depth.png"])


def test_frames_written_before_are_skipped_and_new_ones_completed(tmp_path, capsys,
                                                                  network) -> None:
    inputs, out = tmp_path / "in", tmp_path / "out"
    _pair(inputs, "color/0.png", "depth/0.png", seed=0)
    assert _run(capsys, "--folder", inputs, "--out", out)[0] == EXIT_OK
    first = _contents(out)
    assert network.frames == 1
    code, stdout, err = _run(capsys, "--folder", inputs, "--out", out)
    assert code == EXIT_OK and "nothing to do" in err and network.frames == 1
    assert _contents(out) == first
    _pair(inputs, "color/1.png", "depth/1.png", seed=1)
    code, stdout, _ = _run(capsys, "--folder", inputs, "--out", out)
    assert code == EXIT_OK and network.frames == 2
    assert "completed 1 frame(s)" in stdout and "1 written before" in stdout
    after = _contents(out)
    assert {k: after[k] for k in first if k != MANIFEST_NAME} == {
        k: v for k, v in first.items() if k != MANIFEST_NAME}
    record = json.loads(after[MANIFEST_NAME])
    assert {v["frame"] for v in record["files"].values()} == {"0", "1"}


def test_other_settings_need_overwrite_which_replaces_only_todes_files(tmp_path, capsys,
                                                                       network) -> None:
    inputs, out = tmp_path / "in", tmp_path / "out"
    _pair(inputs, "color/0.png", "depth/0.png")
    assert _run(capsys, "--folder", inputs, "--out", out)[0] == EXIT_OK
    assert (out / "0_viz.png").is_file()
    code, _, err = _run(capsys, "--folder", inputs, "--out", out, "--no-viz")
    assert code == EXIT_BAD_INPUT and "--overwrite" in err and network.frames == 1
    code, _, err = _run(capsys, "--folder", inputs, "--out", out, "--no-viz", "--overwrite")
    assert code == EXIT_OK, err
    assert network.frames == 2
    assert not (out / "0_viz.png").exists()  # tode's own stale output of that frame: gone
    # a file of an output's name that tode did not write (or that was changed) is kept
    (out / "0_depth.png").write_bytes(b"mine")
    code, _, err = _run(capsys, "--folder", inputs, "--out", out, "--overwrite")
    assert code == EXIT_BAD_INPUT and "not an unchanged output of tode" in err
    assert (out / "0_depth.png").read_bytes() == b"mine"
    assert network.frames == 2


def test_a_name_differing_only_in_case_is_in_the_way(tmp_path) -> None:
    (tmp_path / "0_Depth.PNG").write_bytes(b"someone's")
    record = OutputRecord.load(tmp_path)
    with pytest.raises(InputError, match=r"0_Depth\.PNG: exists and is not"):
        record.plan([tmp_path / "0_depth.png"], None, overwrite=True)
    assert record.plan([tmp_path / "1_depth.png"], "s", overwrite=False)


def test_a_corrupt_record_is_refused_in_one_line(tmp_path, capsys, network) -> None:
    inputs, out = tmp_path / "in", tmp_path / "out"
    _pair(inputs, "color/0.png", "depth/0.png")
    out.mkdir()
    (out / MANIFEST_NAME).write_text("{not json")
    code, _, err = _run(capsys, "--folder", inputs, "--out", out)
    assert code == EXIT_BAD_INPUT and "not a record of tode's outputs" in err
    assert err.count("\n") == 1


def test_live_out_refuses_an_earlier_runs_folder_unless_overwrite(tmp_path, capsys,
                                                                  network) -> None:
    pytest.importorskip("pyrealsense2", reason="pyrealsense2 (the 'realsense' extra) cannot "
                        "be imported: is the system's libusb-1.0 (Debian libusb-1.0-0) there?")
    from tode.robots.frames import RgbdFrame
    from tode.robots.realsense import write_recording

    rng = np.random.default_rng(3)
    rgb = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
    depth = rng.integers(400, 1200, (H, W)).astype(np.uint16)
    K = np.array([[40.0, 0, W / 2], [0, 40.0, H / 2], [0, 0, 1]])
    recording = tmp_path / "rec.db3"
    write_recording(recording, [RgbdFrame(rgb, depth, 1000.0, K, 0, 0)])
    live = ["live", "--from-file", str(recording), "--no-window", "--out", str(tmp_path / "o")]
    assert tode_main(live) == EXIT_OK
    first = _contents(tmp_path / "o")
    assert MANIFEST_NAME in first and "000000_depth.png" in first
    capsys.readouterr()
    assert tode_main(live) == EXIT_BAD_INPUT
    assert "earlier run's outputs" in capsys.readouterr().err
    assert tode_main([*live, "--overwrite"]) == EXIT_OK
    (tmp_path / "o" / "000000_depth.png").write_bytes(b"mine")
    assert tode_main([*live, "--overwrite"]) == EXIT_BAD_INPUT
    assert (tmp_path / "o" / "000000_depth.png").read_bytes() == b"mine"
