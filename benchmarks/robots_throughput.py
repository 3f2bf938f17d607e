"""Throughput on a robot: frames per second of ``tode complete --bag`` and of ``tode live
--from-file --no-window`` (without and with ``--out DIR``, the files ``tode complete``
writes) at 640x480 and 1280x720, in the default mode, and where the time goes (decode,
network, the rest of the completion, encode and write). Every command runs its frame loop
overlapped (``complete_frames(overlap=True)``: reading, the network and writing on three
threads), so the stages' times overlap and add up to more than the time a frame takes.

Makes ``--frames`` frames from the D435 capture of ``../shared/real`` (1280x720, and
resized to 640x480: colour by area, depth by nearest, K scaled), each shifted a pixel from
the one before; writes them as a ROS 2 bag (MCAP, the RealSense wrapper's topics) and as a
RealSense recording (``.db3``, pyrealsense2's software device) whose depth stream reports
intrinsics of its own (:data:`DEPTH_FOCAL_RATIO`, :data:`DEPTH_PRINCIPAL_SHIFT`, as the
D415 capture's two streams differ), so that ``tode live`` aligns every frame as it would a
camera's; then runs the two commands as a user would, one process each, and reads the
figures they print: frames per second over the frame loop (the model loaded and warmed up
before it), milliseconds per frame of each stage, and the latency of each frame from when
it came in (a recording's frameset reaching the process) to when its outputs were written,
median and p95. Judges the issue's targets (:data:`GOAL_FPS_640` with the default model;
:data:`GOAL_FPS_FAST` with a fast model, none shipped: docs/pretrained.md). Writes
``benchmarks/results/robots/throughput.json`` and replaces this benchmark's section of
BENCHMARKS.md (``--no-write`` to skip).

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
#: the goal of the fast model (issue #34 item 4) at 640x480; none is shipped (no student
#: passed its accuracy bar: docs/pretrained.md, "Tried, not shipped: a fast student")
GOAL_FPS_FAST = 30.0
#: the recording's depth stream against its colour stream: focal lengths x this, principal
#: point moved by these pixels at 640x360 (the D415 capture's streams: fx 443.9 against
#: 454.4, cx +3.4, cy +13.4), scaled to the frame size
DEPTH_FOCAL_RATIO = 443.9 / 454.4
DEPTH_PRINCIPAL_SHIFT = (3.4, 13.4)
DEPTH_SHIFT_SIZE = (640, 360)
PERIOD_NS = 33_333_333
RESULTS = ROOT / "benchmarks" / "results" / "robots" / "throughput.json"
BAG_FPS = re.compile(r"in ([\d.]+) s \(([\d.]+) frames per second\)")
LIVE_FPS = re.compile(r"completed (\d+) frame\(s\) in ([\d.]+) s: ([\d.]+) frames per second "
                      r"kept up; (\d+) dropped")
STAGES = re.compile(r"ms per frame: (.*?)(?:; median|$)", re.MULTILINE)
MEDIAN = re.compile(r"median ([\d.]+) ms from frame to frame \(([\d.]+) fps\)")
LATENCY = re.compile(r"latency from frame in to written: median ([\d.]+), p95 ([\d.]+) ms")
STAGE = re.compile(r"((?:[a-z+]+ )*?[a-z+]+) ([\d.]+)")
INNER = "of which "
#: the engine mode a command names on stderr (``tode.deploy.modes``' "mode NAME (why; ran)")
MODE = re.compile(r"\bmode ([a-z]+-[a-z0-9]+) \(")
LIVE_COMMAND = "live --from-file --no-window"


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


def depth_intrinsics(K: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """The depth stream's intrinsics for colour intrinsics ``K`` at ``size`` (width,
    height): as far from the colour's as the D415 capture's (:data:`DEPTH_FOCAL_RATIO`)."""
    depth_K = np.array(K, dtype=np.float64)
    depth_K[0, 0] *= DEPTH_FOCAL_RATIO
    depth_K[1, 1] *= DEPTH_FOCAL_RATIO
    depth_K[0, 2] += DEPTH_PRINCIPAL_SHIFT[0] * size[0] / DEPTH_SHIFT_SIZE[0]
    depth_K[1, 2] += DEPTH_PRINCIPAL_SHIFT[1] * size[1] / DEPTH_SHIFT_SIZE[1]
    return depth_K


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


def latency(stderr: str) -> dict[str, float]:
    """The median and p95 latency (ms) of the summary line."""
    median, p95 = LATENCY.findall(stderr)[-1]
    return {"median_ms": float(median), "p95_ms": float(p95)}


def stages(stderr: str) -> dict[str, float]:
    """The ``ms per frame`` line as {stage: ms}."""
    line = STAGES.findall(stderr)[-1]
    return {name.removeprefix(INNER): float(ms) for name, ms in STAGE.findall(line)}


def mode(stderr: str) -> str:
    """The engine mode the command said it ran."""
    found = MODE.findall(stderr)
    if not found:
        raise SystemExit(f"no engine mode named in the command's stderr: {stderr[-500:]}")
    return found[-1]


def measure(size: tuple[int, int], count: int, folder: Path) -> dict[str, dict]:
    """Both commands on ``count`` frames at ``size``."""
    frames = make_frames(size, count)
    name = f"{size[0]}x{size[1]}"
    bag, recording = folder / f"{name}.mcap", folder / f"{name}.db3"
    write_bag(bag, frames)
    write_recording(recording, frames, depth_K=depth_intrinsics(frames[0].K, size))
    out, err = tode("complete", "--bag", bag, "--out", folder / f"{name}-out.mcap")
    seconds, fps = (float(v) for v in BAG_FPS.search(out).groups())
    rows = {"complete --bag": {"frames": count, "seconds": seconds, "fps": fps,
                               "mode": mode(err), "median_fps": median_fps(err),
                               "latency": latency(err), "ms_per_frame": stages(err)}}
    for command, extra in ((LIVE_COMMAND, ()), (f"{LIVE_COMMAND} --out DIR",
                            ("--out", folder / f"{name}-files"))):
        out, err = tode("live", "--from-file", recording, "--no-window", *extra)
        done, seconds, fps, dropped = LIVE_FPS.search(out).groups()
        rows[command] = {"frames": int(done), "seconds": float(seconds), "fps": float(fps),
                         "dropped": int(dropped), "mode": mode(err),
                         "median_fps": median_fps(err),
                         "latency": latency(err), "ms_per_frame": stages(err)}
    return rows


def report(results: dict[str, dict[str, dict]], frames: int) -> str:
    """BENCHMARKS.md's section."""
    live_640 = results["640x480"][LIVE_COMMAND]
    fps_640 = live_640["median_fps"]
    verdict = "**met**" if fps_640 >= GOAL_FPS_640 else "**NOT met**"
    modes = sorted({row["mode"] for rows in results.values() for row in rows.values()})
    lines = [
        "## Throughput on a robot (`benchmarks/robots_throughput.py`)",
        "",
        f"Frames per second of `tode complete --bag` (a ROS 2 MCAP bag with the RealSense "
        f"wrapper's topics, output bag with the input copied) and `tode live --from-file "
        f"--no-window` (a RealSense `.db3` recording, every frame; and with `--out DIR`, "
        f"the per-frame files, not part of the goal) on {frames} frames of the "
        f"D435 capture, in this CPU's default mode, {' / '.join(modes)} as the commands "
        "said (the bundled model at 160x120; `tode.deploy.modes.default_mode`), "
        "over the frame loop (model loaded and warmed up before it), as the run's mean and "
        "from the median time between completed frames. This machine's scheduler pauses "
        "and resumes whole processes while other jobs run: the mean includes those pauses, "
        "the median does not, so the goals are judged on the median. The latency of a "
        "frame runs from when it came in (a recording's frameset reaching the process, "
        "before its alignment; a bag's frame once read) to when its outputs were written. "
        "The recording's depth stream has intrinsics of its own (as far from the colour's "
        "as the D415 capture's), so `tode live` aligns every frame. Goals (`tode live "
        f"--from-file --no-window`, 640x480): {GOAL_FPS_640:g} fps with the default model: "
        f"{verdict} ({fps_640:.1f} fps; latency p95 {live_640['latency']['p95_ms']:.0f} ms); "
        f"{GOAL_FPS_FAST:g} fps with the fast model: not measured (no fast model is "
        "shipped: no student passed its accuracy bar, docs/pretrained.md).",
        "",
        f"Machine: {machine_line()}. Command: `{command_line()}`",
        "",
        "| size | command | frames completed | fps over the run | fps, median frame to frame "
        "| latency median / p95 (ms) | ms per frame: where the time goes |",
        "|---|---|---:|---:|---:|---:|---|",
    ]
    for size, rows in results.items():
        for command, row in rows.items():
            parts = ", ".join(f"{stage} {ms:.1f}" for stage, ms in row["ms_per_frame"].items())
            lines.append(f"| {size} | `tode {command}` | {row['frames']} | {row['fps']:.1f} | "
                         f"{row['median_fps']:.1f} | {row['latency']['median_ms']:.0f} / "
                         f"{row['latency']['p95_ms']:.0f} | {parts} |")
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
