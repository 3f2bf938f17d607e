"""Data-loading speed: one 1280x720 TransCG-format frame read and resized to 320x240.

Writes ``--frames`` synthetic frames in the TransCG layout (photograph-like colour with
sensor noise, uint16 millimetre depth with holes, GT, 0/1 mask) to a temporary folder,
then times ``open_dataset("transcg", ..., size=(320, 240))[i]`` (decode four PNGs, resize,
make tensors) on one core: OpenCV and torch are limited to one thread here. Reports the
median and 90th percentile of CPU and wall time over frames and repeats, and replaces this
benchmark's section of BENCHMARKS.md (``--no-write`` to skip).

Run: ``.venv/bin/python benchmarks/data_speed.py [--frames 20] [--repeats 3]``
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import torch
from bench_report import command_line, machine_line, update_section

from tode.data import open_dataset
from tode.data.io import _imread
from tode.data.png import pixel_format, wuffs_decode

NATIVE = (1280, 720)
TARGET = (320, 240)
BUDGET_MS = 25.0
#: D435 collector intrinsics at 1280x720 (datasets.md)
D435_K = np.array([[927.17, 0, 651.32], [0, 927.37, 349.62], [0, 0, 1]])
#: colour sensor noise (8-bit levels) and depth noise (mm) of the stand-in frames
RGB_NOISE = 2.0
DEPTH_NOISE_MM = 1.5
HOLE_FRACTION = 0.1


def synth_frame(rng: np.random.Generator) -> tuple[np.ndarray, ...]:
    """A photograph-like 1280x720 frame: RGB uint8, raw and GT depth uint16 mm, 0/1 mask."""
    width, height = NATIVE
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    base = rng.uniform(60, 200, 3)
    rgb = np.stack([base[c] + 40 * np.sin(u / (90 + 30 * c)) * np.cos(v / 70) for c in range(3)],
                   axis=-1)
    depth = 600 + 0.4 * v + 0.1 * u
    mask = np.zeros((height, width), dtype=np.uint8)
    for _ in range(6):
        centre = (int(rng.integers(100, width - 100)), int(rng.integers(100, height - 100)))
        axes = (int(rng.integers(30, 120)), int(rng.integers(30, 120)))
        colour = tuple(float(c) for c in rng.uniform(0, 255, 3))
        cv2.ellipse(rgb, centre, axes, 0, 0, 360, colour, thickness=-1)
        cv2.ellipse(depth, centre, axes, 0, 0, 360, float(rng.uniform(450, 800)), thickness=-1)
        cv2.ellipse(mask, centre, axes, 0, 0, 360, 1, thickness=-1)
    rgb = np.clip(rgb + rng.normal(0, RGB_NOISE, rgb.shape), 0, 255).astype(np.uint8)
    gt = np.round(depth).astype(np.uint16)
    raw = np.round(depth + rng.normal(0, DEPTH_NOISE_MM, depth.shape)).astype(np.uint16)
    raw[rng.random(raw.shape) < HOLE_FRACTION] = 0
    return rgb, raw, gt, mask


def write_dataset(root: Path, frames: int, seed: int = 0) -> None:
    """``frames`` D435 frames in one TransCG scene under ``root``."""
    rng = np.random.default_rng(seed)
    (root / "camera_intrinsics").mkdir(parents=True)
    np.save(root / "camera_intrinsics/1-camIntrinsics-D435.npy", D435_K)
    np.save(root / "camera_intrinsics/2-camIntrinsics-L515.npy", D435_K)
    (root / "metadata.json").write_text(json.dumps({"train": [1], "test": []}))
    scene = root / "scene1"
    scene.mkdir()
    (scene / "metadata.json").write_text(json.dumps({
        "type": "cluttered", "D435_valid_perspective_list": list(range(frames)),
        "L515_valid_perspective_list": []}))
    for p in range(frames):
        rgb, raw, gt, mask = synth_frame(rng)
        folder = scene / str(p)
        folder.mkdir()
        cv2.imwrite(str(folder / "rgb1.png"), cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
        cv2.imwrite(str(folder / "depth1.png"), raw)
        cv2.imwrite(str(folder / "depth1-gt.png"), gt)
        cv2.imwrite(str(folder / "depth1-gt-mask.png"), mask)


def measure(root: Path, repeats: int) -> tuple[np.ndarray, np.ndarray]:
    """Wall and CPU milliseconds per frame read (all frames x repeats), after a warm-up.

    CPU time is what one quiet core would take: the read is single-threaded here, so on a
    shared, loaded machine it is the fairer figure; both are reported.
    """
    dataset = open_dataset("transcg", root, "train", camera="d435", size=TARGET)
    dataset[0]
    wall, cpu = [], []
    for _ in range(repeats):
        for index in range(len(dataset)):
            start, start_cpu = time.perf_counter(), time.process_time()
            dataset[index]
            cpu.append((time.process_time() - start_cpu) * 1000.0)
            wall.append((time.perf_counter() - start) * 1000.0)
    return np.array(wall), np.array(cpu)


#: the frame's four PNGs, each decoded as the TransCG reader does
FRAME_PNGS = (("rgb1.png", cv2.IMREAD_COLOR, True), ("depth1.png", cv2.IMREAD_UNCHANGED, False),
              ("depth1-gt.png", cv2.IMREAD_UNCHANGED, False),
              ("depth1-gt-mask.png", cv2.IMREAD_UNCHANGED, False))


def _ours(path: Path, flag: int, rgb: bool) -> None:
    _imread(path, flag, rgb)


def _wuffs_alone(path: Path, flag: int, rgb: bool) -> None:
    data = path.read_bytes()
    wuffs_decode(data, pixel_format(data, flag, rgb))


def _opencv(path: Path, flag: int, rgb: bool) -> None:
    image = cv2.imread(str(path), flag)
    if rgb:
        cv2.cvtColor(image, cv2.COLOR_BGR2RGB)


#: decoders compared on the frame's PNGs: the reader's, and the two it improves on
DECODERS = {"tode.data.png (libdeflate + numpy unfilter)": _ours,
            "Wuffs alone (pywuffs)": _wuffs_alone, "OpenCV (libpng)": _opencv}


def decode_ms(root: Path, decode: Callable[[Path, int, bool], None], repeats: int = 5) -> float:
    """Median CPU milliseconds to decode one frame's four PNGs with ``decode``."""
    folder = root / "scene1" / "0"
    times = []
    for _ in range(repeats):
        start = time.process_time()
        for name, flag, rgb in FRAME_PNGS:
            decode(folder / name, flag, rgb)
        times.append((time.process_time() - start) * 1000.0)
    return float(np.median(times))


def section(wall: np.ndarray, cpu: np.ndarray, decoding: dict[str, float], frames: int,
            repeats: int) -> str:
    """The markdown section this benchmark owns in BENCHMARKS.md."""
    verdict = "met" if np.median(cpu) <= BUDGET_MS else "NOT met"
    rows = [f"| decoding the four PNGs: {name} | {ms:.1f} | |" for name, ms in decoding.items()]
    return "\n".join([
        "## Data loading (`benchmarks/data_speed.py`)",
        "",
        f"One TransCG-format frame ({NATIVE[0]}x{NATIVE[1]} PNGs: colour, raw depth, GT, "
        f"mask) read with `open_dataset('transcg', ..., size=(320, 240))` and resized to "
        f"{TARGET[0]}x{TARGET[1]}, one core (OpenCV and torch at 1 thread), {frames} frames "
        f"x {repeats} repeats. Budget {BUDGET_MS:.0f} ms: **{verdict}**.",
        "",
        f"Machine: {machine_line()}. Command: `{command_line()}`",
        "",
        "| figure | median ms | p90 ms |",
        "|---|---|---|",
        f"| CPU time per frame (one quiet core) | {np.median(cpu):.1f} | "
        f"{np.percentile(cpu, 90):.1f} |",
        f"| wall time per frame (this shared machine) | {np.median(wall):.1f} | "
        f"{np.percentile(wall, 90):.1f} |",
        *rows,
        "",
        "PNG decoding is nearly all of it, and inflating the compressed rows is most of "
        "decoding. The reader inflates 16-bit depth and 8-bit colour PNGs with libdeflate "
        "(about twice zlib's speed) and undoes the None/Sub/Up row filters that OpenCV "
        "writes with numpy running sums; rows with the Average or Paeth filters are "
        "unfiltered by Wuffs from an uncompressed copy, and other PNGs (the 8-bit mask) go "
        "to Wuffs whole. Pixels are identical to OpenCV's (tests). Colour comes straight "
        "out in RGB order and depth stays uint16 until the nearest resize has picked the "
        "returned pixels. The rest of the frame is the area resize of the colour image "
        "(about 1 ms) and making tensors. This shared machine's speed drifts by 10-25% "
        "within a day: compare rows of one run, not runs.",
    ])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=20)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--no-write", action="store_true", help="leave BENCHMARKS.md alone")
    args = parser.parse_args()
    cv2.setNumThreads(1)
    torch.set_num_threads(1)
    with tempfile.TemporaryDirectory() as tmp:
        write_dataset(Path(tmp), args.frames)
        wall, cpu = measure(Path(tmp), args.repeats)
        decoding = {name: decode_ms(Path(tmp), decode) for name, decode in DECODERS.items()}
    text = section(wall, cpu, decoding, args.frames, args.repeats)
    print(text)
    if not args.no_write:
        update_section("data_speed", text)


if __name__ == "__main__":
    main()
