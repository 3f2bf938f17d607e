"""Throughput on a robot: frames per second of ``tode complete --bag`` and of ``tode live
--from-file --no-window`` (without and with ``--out DIR``, the files ``tode complete``
writes) at 640x480 and 1280x720, in the default mode, and where the time goes (decode,
network, the rest of the completion, encode and write). Every command runs its frame loop
overlapped (``complete_frames(overlap=True)``: reading, the network and writing on three
threads), so the stages' times overlap and add up to more than the time a frame takes.

Makes ``--frames`` frames from the D435 capture of ``../shared/real`` (1280x720, and
resized to 640x480: colour by area, depth by nearest, K scaled), each shifted a pixel from
the one before; writes them as a ROS 2 bag (MCAP, the RealSense wrapper's topics) and as a
RealSense recording (``.db3``, pyrealsense2's software device); then runs the two commands
as a user would, one process each, and reads the figures they print: frames per second
over the frame loop (the model loaded and warmed up before it) and milliseconds per frame
of each stage. Writes ``benchmarks/results/robots/throughput.json`` and replaces this
benchmark's section of BENCHMARKS.md (``--no-write`` to skip).

Run: ``.venv/bin/python benchmarks/robots_throughput.py [--frames 60]``
"""

from __future__ import annotations

import argparse
import json
import os
import re
import subprocess
import sys
import tempfile
from pathlib import Path

import cv2
import numpy as np
from bench_report import ROOT, command_line, machine_line, update_section

from tode.fileio import write_text_atomic
from tode.geometry import scale_intrinsics
from tode.robots.bags import (
    DEFAULT_DEPTH_TOPIC,
    DEFAULT_FRAME_ID,
    DEFAULT_INFO_TOPIC,
    DEFAULT_RGB_TOPIC,
    BagOutput,
    CameraInfo,
    image_message,
    info_message,
)
from tode.robots.frames import RgbdFrame
from tode.robots.realsense import write_recording

REAL = ROOT.parent / "shared" / "real" / "transcg-collector-d435"
SIZES = [(640, 480), (1280, 720)]
GOAL_FPS_640 = 15.0
PERIOD_NS = 33_333_333
RESULTS = ROOT / "benchmarks" / "results" / "robots" / "throughput.json"
BAG_FPS = re.compile(r"in ([\d.]+) s \(([\d.]+) frames per second\)")
LIVE_FPS = re.compile(r"completed (\d+) frame\(s\) in ([\d.]+) s: ([\d.]+) frames per second "
                      r"kept up; (\d+) dropped")
STAGES = re.compile(r"ms per frame: (.*?)(?:; median|$)", re.MULTILINE)
MEDIAN = re.compile(r"median ([\d.]+) ms from frame to frame \(([\d.]+) fps\)")
STAGE = re.compile(r"((?:[a-z+]+ )*?[a-z+]+) ([\d.]+)")
INNER = "of which "


def make_frames(size: tuple[int, int], count: int) -> list[RgbdFrame]:
    """``count`` frames of the D435 capture at ``size`` (width, height)."""
    rgb = cv2.cvtColor(cv2.imread(str(REAL / "rgb.png")), cv2.COLOR_BGR2RGB)
    depth = cv2.imread(str(REAL / "depth.png"), cv2.IMREAD_UNCHANGED)
    info = json.loads((REAL / "intrinsics.json").read_text())
    K = np.array([[info["fx"], 0, info["cx"]], [0, info["fy"], info["cy"]], [0, 0, 1]])
    native = (rgb.shape[1], rgb.shape[0])
    if size != native:
        rgb = cv2.resize(rgb, size, interpolation=cv2.INTER_AREA)
        depth = cv2.resize(depth, size, interpolation=cv2.INTER_NEAREST)
        K = scale_intrinsics(K, native, size)
    return [RgbdFrame(np.roll(rgb, n, axis=1), np.roll(depth, n, axis=1), 1000.0, K,
                      n * PERIOD_NS, n, DEFAULT_FRAME_ID) for n in range(count)]


def write_bag(path: Path, frames: list[RgbdFrame]) -> None:
    """The frames as the RealSense ROS 2 wrapper records them."""
    bag = BagOutput(path)
    store = bag.store
    for frame in frames:
        stamp = frame.stamp_ns
        height, width = frame.depth.shape
        info = CameraInfo.pinhole(frame.K, width, height, stamp)
        bag.write(DEFAULT_RGB_TOPIC, image_message(store, frame.rgb, "rgb8", stamp,
                                                   frame.frame_id), stamp)
        bag.write(DEFAULT_DEPTH_TOPIC, image_message(store, frame.depth, "16UC1", stamp,
                                                     frame.frame_id), stamp)
        bag.write(DEFAULT_INFO_TOPIC, info_message(store, info, stamp, frame.frame_id), stamp)
    bag.close()


def tode(*argv: object) -> tuple[str, str]:
    """Run a tode command in its own process; (stdout, stderr)."""
    env = {**os.environ, "PYTHONPATH": str(ROOT / "src")}
    done = subprocess.run([sys.executable, "-m", "tode.cli", *map(str, argv)], env=env,
                          capture_output=True, text=True, check=False)
    if done.returncode:
        raise SystemExit(f"tode {argv[0]} failed ({done.returncode}): {done.stderr[-2000:]}")
    return done.stdout, done.stderr


def median_fps(stderr: str) -> float:
    """The frames per second of the median time from frame to frame."""
    return float(MEDIAN.findall(stderr)[-1][1])


def stages(stderr: str) -> dict[str, float]:
    """The ``ms per frame`` line as {stage: ms}."""
    line = STAGES.findall(stderr)[-1]
    return {name.removeprefix(INNER): float(ms) for name, ms in STAGE.findall(line)}


def measure(size: tuple[int, int], count: int, folder: Path) -> dict[str, dict]:
    """Both commands on ``count`` frames at ``size``."""
    frames = make_frames(size, count)
    name = f"{size[0]}x{size[1]}"
    bag, recording = folder / f"{name}.mcap", folder / f"{name}.db3"
    write_bag(bag, frames)
    write_recording(recording, frames)
    out, err = tode("complete", "--bag", bag, "--out", folder / f"{name}-out.mcap")
    seconds, fps = (float(v) for v in BAG_FPS.search(out).groups())
    rows = {"complete --bag": {"frames": count, "seconds": seconds, "fps": fps,
                               "median_fps": median_fps(err), "ms_per_frame": stages(err)}}
    for command, extra in (("live --from-file --no-window", ()),
                           ("live --from-file --no-window --out DIR",
                            ("--out", folder / f"{name}-files"))):
        out, err = tode("live", "--from-file", recording, "--no-window", *extra)
        done, seconds, fps, dropped = LIVE_FPS.search(out).groups()
        rows[command] = {"frames": int(done), "seconds": float(seconds), "fps": float(fps),
                         "dropped": int(dropped), "median_fps": median_fps(err),
                         "ms_per_frame": stages(err)}
    return rows


def report(results: dict[str, dict[str, dict]], frames: int) -> str:
    """BENCHMARKS.md's section."""
    fps_640 = min(row["median_fps"] for command, row in results["640x480"].items()
                  if "--out" not in command)
    verdict = "**met**" if fps_640 >= GOAL_FPS_640 else "**NOT met**"
    lines = [
        "## Throughput on a robot (`benchmarks/robots_throughput.py`)",
        "",
        f"Frames per second of `tode complete --bag` (a ROS 2 MCAP bag with the RealSense "
        f"wrapper's topics, output bag with the input copied) and `tode live --from-file "
        f"--no-window` (a RealSense `.db3` recording, every frame; and with `--out DIR`, "
        f"the per-frame files, not part of the goal) on {frames} frames of the "
        "D435 capture, in this CPU's default mode (the bundled model at 160x120; "
        "`tode.deploy.modes.default_mode`), "
        "over the frame loop (model loaded and warmed up before it), as the run's mean and "
        "from the median time between completed frames. This machine's scheduler pauses "
        "and resumes whole processes while other jobs run: the mean includes those pauses, "
        "the median does not, so the goal is judged on the median. Goal: "
        f"{GOAL_FPS_640:g} fps at 640x480: {verdict} ({fps_640:.1f} fps, the slower "
        "command without `--out`).",
        "",
        f"Machine: {machine_line()}. Command: `{command_line()}`",
        "",
        "| size | command | frames completed | fps over the run | fps, median frame to frame "
        "| ms per frame: where the time goes |",
        "|---|---|---:|---:|---:|---|",
    ]
    for size, rows in results.items():
        for command, row in rows.items():
            parts = ", ".join(f"{stage} {ms:.1f}" for stage, ms in row["ms_per_frame"].items())
            lines.append(f"| {size} | `tode {command}` | {row['frames']} | {row['fps']:.1f} | "
                         f"{row['median_fps']:.1f} | {parts} |")
    lines += ["", "Stages: *decode* reads and decodes the messages (bag); *next frame* "
              "waits for the next aligned frame (live; a producer thread reads, aligns and "
              "copies the frames meanwhile); *complete* is "
              "`DepthCompleter.complete`: resizing to and from the network size, the "
              "network (shown apart) and the policy; *encode+write* serialises and writes "
              "the output bag's messages (the input messages are converted inside *decode* "
              "and written with the completion); *files* writes `--out`'s depth, mask, "
              "picture and point cloud. The three stages run at once on their own threads "
              "(reading, the network, the sinks), so their times add up to more than the "
              "time from frame to frame."]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=60)
    parser.add_argument("--no-write", action="store_true")
    args = parser.parse_args()
    results = {}
    with tempfile.TemporaryDirectory(prefix="tode-robots-bench-") as folder:
        for size in SIZES:
            results[f"{size[0]}x{size[1]}"] = measure(size, args.frames, Path(folder))
            print(json.dumps(results, indent=1), flush=True)
    text = report(results, args.frames)
    print(text)
    if not args.no_write:
        RESULTS.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(RESULTS, json.dumps({"machine": machine_line(),
                                               "command": command_line(),
                                               "results": results}, indent=1) + "\n")
        update_section("robots_throughput", text)


if __name__ == "__main__":
    main()
