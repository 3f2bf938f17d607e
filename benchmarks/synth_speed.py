"""Seconds per synthetic frame at 320x240, 16 spp, on one core.

Renders a few frames with one worker (Dr.Jit/Mitsuba limited to the calling thread) and
reports the time of each stage: scene loading (once per scene, shared by its views), the
colour path tracing, the ground-truth renders, the background AOV render (glass
removed, inside the mask's bounding box), the sensor model, and the whole frame of
``render_dataset`` (PNGs written). Each stage is given as CPU seconds of this process
(``time.process_time``; what a quiet core needs, since the render runs on one thread) and
wall seconds (inflated on a busy shared machine), with the load average. Prints a table and
writes it into BENCHMARKS.md between the ``<!-- synth_speed:start -->`` /
``<!-- synth_speed:end -->`` markers (``bench_report.update_section``).

With ``--profiles`` it measures instead the whole frame of each sensor profile
(``tode synth --sensor``) at the bundled model's training size (160x120, 16 spp) and writes
it between the ``<!-- synth_profiles:start -->`` / ``<!-- synth_profiles:end -->`` markers.

Run: ``.venv/bin/python benchmarks/synth_speed.py [--frames 8] [--profiles]``
"""

from __future__ import annotations

import argparse
import functools
import os
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from bench_report import command_line, machine_line, update_section

from tode.synth import dataset, profiles, render, scene, sensor

WIDTH, HEIGHT, SPP = 320, 240, 16
TARGET_S = 1.5
SECTION = "synth_speed"
PROFILE_SECTION = "synth_profiles"
#: the bundled model's training size and sample count (docs/pretrained.md)
PROFILE_WIDTH, PROFILE_HEIGHT, PROFILE_VIEWS = 160, 120, 2
STAGES = ("scene load", "colour", "ground truth", "background AOV", "sensor model")
#: not a stage: the ground truth as Mitsuba's aov integrator renders it (what the emitter
#: renders replaced), timed on the same views so that the saving is measured in this run
AOV_REFERENCE = "ground truth with the aov integrator (replaced; reference only)"


def _timed(times: dict[str, list[tuple[float, float]]], stage: str, fn: Callable[..., Any],
           *args: Any) -> Any:
    """Return ``fn(*args)``, appending its (CPU s, wall s) to ``times[stage]``."""
    cpu, wall = time.process_time(), time.perf_counter()
    out = fn(*args)
    times[stage].append((time.process_time() - cpu, time.perf_counter() - wall))
    return out


def measure(frames: int, seed: int) -> dict[str, tuple[float, float]]:
    """Mean (CPU, wall) seconds per frame of each stage over ``frames`` frames (views of
    scenes with ``DEFAULT_VIEWS_PER_SCENE`` views; scene loading is spread over them), and
    of :data:`AOV_REFERENCE`."""
    mi = render.ensure_variant()
    render.set_single_thread()
    K = scene.intrinsics(WIDTH, HEIGHT)
    aov = mi.load_dict({"type": "aov", "aovs": "pp:position,nn:sh_normal,si:shape_index"})
    times: dict[str, list[tuple[float, float]]] = {k: [] for k in (*STAGES, AOV_REFERENCE)}
    views = dataset.DEFAULT_VIEWS_PER_SCENE
    renderer: render.SceneRenderer | None = None
    spec: scene.SceneSpec | None = None
    for k in range(frames):
        if k % views == 0:
            spec = scene.sample_scene(seed, k // views)
            renderer = _timed(times, "scene load", render.SceneRenderer, spec, WIDTH, HEIGHT)
        assert renderer is not None and spec is not None
        view = scene.sample_view(seed, spec, k)
        linear = _timed(times, "colour", renderer.colour, view, SPP, scene.render_seed(seed, k))
        depth, normals, instance, shiny = _timed(times, "ground truth", renderer.ground_truth,
                                                 view)
        gt_sensor = render._sensor(mi, view, WIDTH, HEIGHT, gt=True, spp=1, seed=0)
        _timed(times, AOV_REFERENCE, functools.partial(
            mi.render, renderer.scene, sensor=gt_sensor, integrator=aov, spp=1))
        behind = _timed(times, "background AOV", renderer.behind, view, depth, instance)
        _timed(times, "sensor model", sensor.simulate, depth, behind, instance, normals,
               render.to_srgb8(linear), shiny, K[0, 0], scene.sensor_rng(seed, k))
    return {k: tuple(float(x) for x in np.sum(v, axis=0) / frames) for k, v in times.items()}


def end_to_end(frames: int, seed: int, width: int = WIDTH, height: int = HEIGHT,
               sensor_name: str = "heuristic",
               views: int = dataset.DEFAULT_VIEWS_PER_SCENE) -> tuple[float, float]:
    """(CPU, wall) seconds per frame of ``render_dataset`` with one worker (everything, PNGs
    included)."""
    with tempfile.TemporaryDirectory() as tmp:
        cpu, wall = time.process_time(), time.perf_counter()
        dataset.render_dataset(Path(tmp) / "ds", frames=frames, width=width, height=height,
                               spp=SPP, seed=seed, workers=1, views_per_scene=views,
                               sensor=sensor_name, progress=False)
        return (time.process_time() - cpu) / frames, (time.perf_counter() - wall) / frames


def profile_table(frames: int, seed: int) -> str:
    """The BENCHMARKS section of the per-profile costs (``frames`` frames each)."""
    load_before = os.getloadavg()[0]
    costs = {name: end_to_end(frames, seed, PROFILE_WIDTH, PROFILE_HEIGHT, name, PROFILE_VIEWS)
             for name in profiles.PROFILES}
    load_after = os.getloadavg()[0]
    heuristic_cpu = costs["heuristic"][0]
    rows = [f"| {name} | {cpu:.2f} | {cpu / heuristic_cpu:.2f}x | {wall:.2f} |"
            for name, (cpu, wall) in costs.items()]
    mix_cpu = sum(profiles.MIX_WEIGHTS[n] * costs[n][0] for n in profiles.MIX_WEIGHTS)
    rows.append(f"| mix (weighted by `MIX_WEIGHTS`) | {mix_cpu:.2f} | "
                f"{mix_cpu / heuristic_cpu:.2f}x | |")
    return "\n".join([
        "## Sensor profiles: render cost (`benchmarks/synth_speed.py --profiles`)", "",
        f"{PROFILE_WIDTH}x{PROFILE_HEIGHT}, {SPP} spp, {PROFILE_VIEWS} views a scene, one "
        f"core, mean of the whole frame of `render_dataset` (PNGs written) over {frames} "
        f"frames per profile (seed {seed}; the same scenes and views for every profile). "
        "The stereo profiles render the infrared pair at twice the frame's size, the "
        "projector's shadow maps and two ambient views; the time-of-flight profile one beam "
        "render at twice the size. 1-minute load average "
        f"{load_before:.1f} before, {load_after:.1f} after (wall seconds grow with it).", "",
        f"{machine_line()}. Command: `{command_line()}`", "",
        "| profile | CPU s per frame | vs heuristic | wall s per frame |", "|---|---|---|---|",
        *rows])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--frames", type=int, default=8)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--no-write", action="store_true", help="leave BENCHMARKS.md alone")
    ap.add_argument("--profiles", action="store_true",
                    help="measure each sensor profile at 160x120 instead")
    args = ap.parse_args()
    if args.profiles:
        render.ensure_variant()
        render.set_single_thread()
        body = profile_table(args.frames, args.seed)
        print(body)
        if not args.no_write:
            update_section(PROFILE_SECTION, body)
        return
    load_before = os.getloadavg()[0]
    stages = measure(args.frames, args.seed)
    total_cpu, total_wall = end_to_end(args.frames, args.seed)
    load_after = os.getloadavg()[0]
    reference = stages.pop(AOV_REFERENCE)
    stage_cpu = sum(c for c, _ in stages.values())
    rows = [f"| {k} | {c:.3f} | {w:.3f} |" for k, (c, w) in stages.items()]
    rows.append(f"| sum of the stages | {stage_cpu:.3f} | "
                f"{sum(w for _, w in stages.values()):.3f} |")
    rows.append(f"| *{AOV_REFERENCE}* | *{reference[0]:.3f}* | *{reference[1]:.3f}* |")
    rows.append(f"| **whole frame (`render_dataset`, 1 worker, PNGs written)** | "
                f"**{total_cpu:.3f}** | **{total_wall:.3f}** |")
    verdict = "met" if total_cpu <= TARGET_S else "NOT met"
    body = "\n".join([
        "## Synthetic data generator speed (`benchmarks/synth_speed.py`)", "",
        f"{WIDTH}x{HEIGHT}, {SPP} spp, one core (Dr.Jit thread count 1), mean over "
        f"{args.frames} frames (seed {args.seed}, {-(-args.frames // 4)} scenes; scene "
        "loading spread over the views of a scene). CPU seconds are this process's CPU time "
        "(the render runs on one thread, so this is what a quiet core takes); wall seconds "
        f"grow with the machine's load (1-minute load average {load_before:.1f} before, "
        f"{load_after:.1f} after). Target: {TARGET_S} CPU s/frame or less -> {verdict}.", "",
        f"{machine_line()}. Command: `{command_line()}`", "",
        "| stage | CPU s per frame | wall s per frame |", "|---|---|---|", *rows])
    print(body)
    if not args.no_write:
        update_section(SECTION, body)


if __name__ == "__main__":
    main()
