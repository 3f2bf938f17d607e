"""Seconds per synthetic frame at 320x240, 16 spp, on one core.

Renders a few frames with one worker (Dr.Jit/Mitsuba limited to the calling thread) and
reports the time of each stage: the colour path tracing, the two ground-truth AOV renders
(with and without the glass), the sensor model, and the whole frame including scene
loading and writing. Prints a table and writes it into BENCHMARKS.md between the
``<!-- synth_speed:start -->`` / ``<!-- synth_speed:end -->`` markers (other sections are
left untouched; the file is created if missing).

Run: ``.venv/bin/python benchmarks/synth_speed.py [--frames 8]``
"""

from __future__ import annotations

import argparse
import os
import platform
import re
import tempfile
import time
from pathlib import Path

import numpy as np

from tode.fileio import write_text_atomic
from tode.synth import dataset, render, scene, sensor

WIDTH, HEIGHT, SPP = 320, 240, 16
TARGET_S = 1.5
START, END = "<!-- synth_speed:start -->", "<!-- synth_speed:end -->"
BENCH_FILE = Path(__file__).resolve().parent.parent / "BENCHMARKS.md"


def measure(frames: int, seed: int) -> dict[str, float]:
    """Mean seconds per frame of each stage over ``frames`` frames (views of 4 scenes)."""
    mi = render.ensure_variant()
    render.set_single_thread()
    K = scene.intrinsics(WIDTH, HEIGHT)
    stages: dict[str, list[float]] = {k: [] for k in
                                      ("scene load", "colour", "GT AOV", "background AOV",
                                       "sensor model")}
    views = dataset.DEFAULT_VIEWS_PER_SCENE
    renderer = None
    for k in range(frames):
        t = time.perf_counter()
        if k % views == 0:
            spec = scene.sample_scene(seed, k // views)
            renderer = render.SceneRenderer(spec, WIDTH, HEIGHT)
        stages["scene load"].append(time.perf_counter() - t)
        view = scene.sample_view(seed, spec, k)
        s = render._sensor(mi, view, WIDTH, HEIGHT, False, SPP, k)
        t = time.perf_counter()
        linear = np.array(mi.render(renderer.scene, sensor=s, integrator=renderer.path,
                                    spp=SPP, seed=k))
        stages["colour"].append(time.perf_counter() - t)
        t = time.perf_counter()
        depth, normals, index = renderer._aov(renderer.scene, view)
        stages["GT AOV"].append(time.perf_counter() - t)
        t = time.perf_counter()
        behind, _, _ = renderer._aov(renderer.background, view)
        stages["background AOV"].append(time.perf_counter() - t)
        t = time.perf_counter()
        sensor.simulate(depth, behind, renderer._instance_lut[index], normals,
                        render.to_srgb8(linear[..., :3]), renderer._shiny_lut[index], K[0, 0],
                        scene.sensor_rng(seed, k))
        stages["sensor model"].append(time.perf_counter() - t)
    return {k: float(np.mean(v)) for k, v in stages.items()}


def end_to_end(frames: int, seed: int) -> float:
    """Seconds per frame of ``render_dataset`` with one worker (everything, PNGs included)."""
    with tempfile.TemporaryDirectory() as tmp:
        s = dataset.render_dataset(Path(tmp) / "ds", frames=frames, width=WIDTH, height=HEIGHT,
                                   spp=SPP, seed=seed, workers=1, progress=False)
    return s["seconds"] / frames


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    args = ap.parse_args()
    stages = measure(args.frames, args.seed)
    total = end_to_end(args.frames, args.seed)
    rows = [f"| {k} | {v:.3f} |" for k, v in stages.items()]
    rows.append(f"| **whole frame (`render_dataset`, 1 worker, PNGs written)** | **{total:.3f}** |")
    cpu = platform.processor() or platform.machine()
    table = "\n".join([
        "## Synthetic data generator speed (`benchmarks/synth_speed.py`)", "",
        f"{WIDTH}x{HEIGHT}, {SPP} spp, one core (Dr.Jit thread count 1), mean over "
        f"{args.frames} frames (seed {args.seed}, {args.frames // 4 or 1} scenes); "
        f"{cpu}, {os.cpu_count()} logical CPUs, shared machine. Target: {TARGET_S} s/frame "
        f"or less -> {'met' if total <= TARGET_S else 'NOT met'}.", "",
        "| stage | seconds per frame |", "|---|---|", *rows])
    print(table)
    text = BENCH_FILE.read_text() if BENCH_FILE.exists() else "# Benchmarks\n"
    block = f"{START}\n{table}\n{END}"
    if START in text and END in text:
        text = re.sub(re.escape(START) + ".*?" + re.escape(END), lambda _: block, text,
                      flags=re.S)
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    write_text_atomic(BENCH_FILE, text)


if __name__ == "__main__":
    main()
