"""The command line's error rule (tode.cli): a bad input is one line and exit code 2; an
error of tode's own code is one line naming its type and exit code 1, with the full trace
under ``--debug`` (anywhere on the command line) or ``TODE_DEBUG=1``.

Internal errors are injected deep in the library (the pairing of a bag's stamps, the
reading of its camera info, the RealSense producer thread), on tiny synthetic bags and
recordings, so no test needs the shared captures or a real model.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from robots_fixtures import make_recording, stand_in_model, write_bag

from tode.cli import DEBUG_ENV
from tode.cli import main as tode_main
from tode.cli_args import EXIT_BAD_INPUT, EXIT_INTERNAL, EXIT_OK

#: the tiny frames: WxH pixels, a flat scene 0.8 m away (inside the bundled range)
WIDTH, HEIGHT = 64, 36
DEPTH_MM = 800
FRAMES = 2
TRACE = "Traceback (most recent call last)"
HINT = "(run with --debug or TODE_DEBUG=1 for the full trace)"
DIVISION = "ZeroDivisionError: division by zero"


def _items(count: int = FRAMES) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """``count`` distinct (rgb, depth mm, K) frames of WIDTH x HEIGHT."""
    K = np.array([[50.0, 0.0, WIDTH / 2], [0.0, 50.0, HEIGHT / 2], [0.0, 0.0, 1.0]])
    rgb = np.arange(HEIGHT * WIDTH * 3, dtype=np.uint8).reshape(HEIGHT, WIDTH, 3)
    depth = np.full((HEIGHT, WIDTH), DEPTH_MM, np.uint16)
    return [(np.roll(rgb, n, axis=1), depth + n, K) for n in range(count)]


def _run(capsys: pytest.CaptureFixture[str], *argv: object) -> tuple[int, str, str]:
    code = tode_main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return code, out, err


def _divide_by_zero(*_args: object, **_kwargs: object) -> None:
    """A stand-in for a bug of tode's own code."""
    _ = 1 / 0


@pytest.fixture
def bag(tmp_path: Path) -> Path:
    """A tiny ROS 2 bag (MCAP) on the RealSense wrapper's topics."""
    pytest.importorskip("rosbags", reason="rosbags (the 'ros' extra) is not installed")
    path = tmp_path / "in"
    write_bag(path, "mcap", _items(), extra_topic=False)
    return path


def test_an_internal_error_is_one_line_with_its_type_and_exit_1(bag, tmp_path, capsys,
                                                                monkeypatch) -> None:
    from tode.robots import bags

    monkeypatch.delenv(DEBUG_ENV, raising=False)
    monkeypatch.setattr(bags, "pair_stamps", _divide_by_zero)
    out = tmp_path / "out.mcap"
    code, _, err = _run(capsys, "complete", "--bag", bag, "--out", out)
    assert code == EXIT_INTERNAL
    assert err.strip() == f"tode complete: internal error: {DIVISION} {HINT}"
    assert not out.exists()


@pytest.mark.parametrize("where", ["before the command", "after the command", "environment"])
def test_debug_prints_the_full_trace(bag, tmp_path, capsys, monkeypatch, where) -> None:
    from tode.robots import bags

    monkeypatch.delenv(DEBUG_ENV, raising=False)
    monkeypatch.setattr(bags, "pair_stamps", _divide_by_zero)
    argv: list[object] = ["complete", "--bag", bag, "--out", tmp_path / "out.mcap"]
    if where == "before the command":
        argv.insert(0, "--debug")
    elif where == "after the command":
        argv.append("--debug")
    else:
        monkeypatch.setenv(DEBUG_ENV, "1")
    code, _, err = _run(capsys, *argv)
    assert code == EXIT_INTERNAL
    assert TRACE in err and "_divide_by_zero" in err and "in scan" in err, err
    assert err.strip().splitlines()[-1] == f"tode complete: internal error: {DIVISION}"


def test_debug_off_in_the_environment_keeps_one_line(bag, tmp_path, capsys,
                                                     monkeypatch) -> None:
    from tode.robots import bags

    monkeypatch.setenv(DEBUG_ENV, "0")
    monkeypatch.setattr(bags, "pair_stamps", _divide_by_zero)
    code, _, err = _run(capsys, "complete", "--bag", bag, "--out", tmp_path / "out.mcap")
    assert code == EXIT_INTERNAL and TRACE not in err
    assert len(err.strip().splitlines()) == 1


def test_a_bug_while_a_bag_is_read_is_not_blamed_on_the_bag(bag, tmp_path, capsys,
                                                           monkeypatch) -> None:
    from tode.robots import bags

    def broken(_msg: object) -> None:
        raise KeyError("k")  # as a bug of tode's own message reading would

    monkeypatch.delenv(DEBUG_ENV, raising=False)
    monkeypatch.setattr(bags.CameraInfo, "from_message", broken)
    code, _, err = _run(capsys, "complete", "--bag", bag, "--out", tmp_path / "out.mcap")
    assert code == EXIT_INTERNAL
    assert err.strip() == f"tode complete: internal error: KeyError: 'k' {HINT}"


def test_debug_also_traces_a_bad_input_and_keeps_its_exit_code(tmp_path, capsys) -> None:
    missing = tmp_path / "none.db3"
    code, _, err = _run(capsys, "--debug", "live", "--from-file", missing, "--no-window")
    assert code == EXIT_BAD_INPUT and TRACE in err
    assert err.strip().splitlines()[-1] == f"tode live: error: {missing}: recording not found"


@pytest.fixture
def recording(tmp_path: Path) -> Path:
    """A tiny RealSense recording, written with pyrealsense2's software device."""
    return make_recording(tmp_path / "rec.db3", _items())


def _last_line(err: str) -> str:
    """The last line of stderr, after tqdm's progress bar (its redraws end in CRs)."""
    return err.strip().splitlines()[-1].rpartition("\r")[2]


def test_an_internal_error_in_the_camera_thread_is_exit_1(recording, capsys,
                                                          monkeypatch) -> None:
    from tode.robots.realsense import RealSenseSource

    stand_in_model(monkeypatch)
    monkeypatch.delenv(DEBUG_ENV, raising=False)
    monkeypatch.setattr(RealSenseSource, "_frame", _divide_by_zero)
    code, _, err = _run(capsys, "live", "--from-file", recording, "--no-window")
    assert code == EXIT_INTERNAL and TRACE not in err
    assert _last_line(err) == f"tode live: internal error: {DIVISION} {HINT}"
    monkeypatch.setenv(DEBUG_ENV, "1")
    code, _, err = _run(capsys, "live", "--from-file", recording, "--no-window")
    assert code == EXIT_INTERNAL
    assert TRACE in err and "in _produce" in err and "_divide_by_zero" in err, err


def test_a_device_error_mid_stream_is_bad_input_in_one_line(recording, capsys,
                                                            monkeypatch) -> None:
    from tode.robots.realsense import RealSenseSource

    def device_error(*_args: object) -> None:
        raise RuntimeError("Frame didn't arrive within 5000\nsecond line")  # pyrealsense2's

    stand_in_model(monkeypatch)
    monkeypatch.setattr(RealSenseSource, "_frame", device_error)
    code, _, err = _run(capsys, "live", "--from-file", recording, "--no-window")
    assert code == EXIT_BAD_INPUT and TRACE not in err
    assert _last_line(err) == f"tode live: error: {recording}: Frame didn't arrive within 5000"


def test_a_recording_with_a_zero_depth_unit_is_bad_input(tmp_path, capsys) -> None:
    # a depth unit of 0 m would divide by zero: the recording's fault, not tode's
    pytest.importorskip("pyrealsense2", reason="pyrealsense2 cannot be imported")
    from tode.robots.frames import RgbdFrame
    from tode.robots.realsense import write_recording

    rgb, depth, K = _items(1)[0]
    rec = tmp_path / "zero.db3"
    write_recording(rec, [RgbdFrame(rgb, depth, float("inf"), K, 0, 0)])  # 1/inf = 0 m
    code, _, err = _run(capsys, "live", "--from-file", rec, "--no-window")
    assert code == EXIT_BAD_INPUT
    assert err.strip() == (f"tode live: error: {rec}: the depth unit is 0.0, not a positive "
                           "number of metres")


def test_a_tiny_recording_plays_through(recording, capsys, monkeypatch) -> None:
    # the recordings above are sound: the errors come from the injected faults alone
    stand_in_model(monkeypatch)
    code, stdout, err = _run(capsys, "live", "--from-file", recording, "--no-window")
    assert code == EXIT_OK, err
    assert f"completed {FRAMES} frame(s)" in stdout


def test_help_gives_the_exit_codes_and_the_debug_flag(capsys) -> None:
    code, out, _ = _run(capsys, "--help")
    assert code == EXIT_OK
    assert "usage: tode [--debug] <command>" in out and f"{DEBUG_ENV}=1" in out
    assert "exit codes: 0 done; 2 bad input" in out and "1 an internal error" in out
