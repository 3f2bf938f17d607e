"""``tode synth``: render a synthetic dataset; ``tode synth preview``: a contact sheet;
``tode synth stats``: the sensor statistics of a dataset against the real D435 ranges."""

from __future__ import annotations

import argparse
from collections.abc import Callable

from tode.cli_args import (
    EXIT_OK,
    SHARD_METAVAR,
    SIZE_FLAG,
    add_deprecated_argument,
    add_limit_argument,
    add_no_progress_argument,
    add_renamed_argument,
    add_size_argument,
    parse_shard,
    parse_size,
)
from tode.errors import InputError
from tode.scale import EXECUTORS, LOCAL, RAY_INSTALL_HINT
from tode.synth import DEFAULT_SPP

#: the rendered image size unless ``--size`` says otherwise
DEFAULT_SIZE = "320x240"
#: contact-sheet frames shown at most unless ``--limit`` says otherwise
DEFAULT_PREVIEW_FRAMES = 8
#: frames read at most per profile by ``tode synth stats`` unless ``--limit`` says otherwise
DEFAULT_STATS_FRAMES = 1000


def build_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tode synth`` (rendering)."""
    p = argparse.ArgumentParser(
        prog="tode synth",
        description="Render synthetic RGB-D frames of transparent objects (Mitsuba 3) with the "
                    "raw depth of a simulated camera (--sensor), in the TransCG layout. "
                    "'tode synth preview DIR --out sheet.png' draws a contact sheet; 'tode "
                    "synth stats DIR' prints the raw depth's statistics per sensor profile.")
    p.add_argument("--out", required=True, help="dataset folder (new, empty, or a dataset "
                   "made with the same settings, which is then completed)")
    add_renamed_argument(p, "--total-frames", "--frames", type=int, required=True, metavar="N",
                         help="frames in the whole dataset (every shard together)")
    add_size_argument(p, "image size, pixels (default %(default)s)", DEFAULT_SIZE)
    add_deprecated_argument(p, "--width", f"{SIZE_FLAG} WxH", type=int)
    add_deprecated_argument(p, "--height", f"{SIZE_FLAG} WxH", type=int)
    p.add_argument("--spp", type=int, default=DEFAULT_SPP,
                   help=f"samples per pixel of the colour image, denoised (default {DEFAULT_SPP})")
    p.add_argument("--seed", type=int, default=0, help="dataset seed")
    p.add_argument("--workers", type=int, default=1, help="parallel processes (one core each)")
    p.add_argument("--views", type=int, default=4, help="camera views per scene")
    p.add_argument("--shard", type=parse_shard, default=(0, 1), metavar=SHARD_METAVAR,
                   help="render only share i (0-based) of N, e.g. a job-array task")
    p.add_argument("--sensor", default="heuristic", metavar="NAME",
                   help="depth-sensor profile, one registered in tode.synth.profiles: d435 / "
                   "d415 (active stereo simulated physically), l515 (time of flight), "
                   "heuristic (the statistical D435-like model), or mix (one drawn per "
                   "scene; what the bundled model trains on). Default: heuristic")
    p.add_argument("--executor", choices=EXECUTORS, default=LOCAL,
                   help="where the frames are rendered: local (--workers processes here, "
                   f"default) or ray (one Ray actor per CPU of the cluster ray.init() reaches: "
                   f"$RAY_ADDRESS, a 'ray start' cluster, else this machine; {RAY_INSTALL_HINT}"
                   "); the same files either way")
    add_no_progress_argument(p, old=("--quiet",))
    return p


def build_preview_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tode synth preview``."""
    p = argparse.ArgumentParser(prog="tode synth preview",
                                description="Contact sheet: RGB, raw, GT depth, mask per frame.")
    p.add_argument("root", help="dataset folder")
    p.add_argument("--out", required=True, help="PNG to write")
    add_limit_argument(p, "frames shown at most (default %(default)s)",
                       DEFAULT_PREVIEW_FRAMES, old=("--frames",))
    return p


def build_stats_parser() -> argparse.ArgumentParser:
    """The argument parser of ``tode synth stats``."""
    p = argparse.ArgumentParser(prog="tode synth stats",
                                description="Raw-vs-GT depth statistics of a dataset per "
                                            "sensor profile, pooled and their spread over "
                                            "frames, next to the real cameras' ranges.")
    p.add_argument("root", help="dataset folder (TransCG layout)")
    add_limit_argument(p, "frames read at most per profile (default %(default)s)",
                       DEFAULT_STATS_FRAMES, old=("--max-frames",))
    p.add_argument("--grasping", action="store_true",
                   help="only grasping views: camera 0.3-1.2 m from its target, the objects "
                        "(frame.json)")
    return p


#: the subcommands of ``tode synth`` (its first argument) -> their parsers
SUBCOMMAND_PARSERS: dict[str, Callable[[], argparse.ArgumentParser]] = {
    "preview": build_preview_parser, "stats": build_stats_parser}


def _coverage(lo: float, hi: float, p_lo: float, p_hi: float) -> str:
    """How a real range [lo, hi] sits in a simulated per-frame spread [p_lo, p_hi]."""
    if p_lo <= lo and hi <= p_hi:
        return "covered"
    return "overlaps" if p_lo <= hi and lo <= p_hi else "OUTSIDE"


def _stats(argv: list[str]) -> int:
    args = build_stats_parser().parse_args(argv)
    from tode.synth.profiles import REGISTRY
    from tode.synth.sensor import GRASPING_DISTANCE_M, SPREAD_PERCENTILES, dataset_statistics

    distance = GRASPING_DISTANCE_M if args.grasping else None
    spread_names = [f"p{q:g}" for q in SPREAD_PERCENTILES]
    for profile, stats in dataset_statistics(args.root, args.limit, distance).items():
        entry = REGISTRY.get(profile)
        real_name, ranges = (entry.real_name, entry.real_ranges) if entry else ("", {})
        views = " (grasping views)" if args.grasping else ""
        print(f"{stats.frames} frames of {args.root}{views}, sensor profile {profile}")
        print(f"{'statistic':24s} {'pooled':>8s} " + " ".join(f"{n:>8s}" for n in spread_names)
              + f"   {real_name}: in the {spread_names[0]}-{spread_names[-1]} spread?")
        for key, value in stats.pooled.items():
            spread = stats.spread[key]
            lo, hi = ranges.get(key, (None, None))
            real = "" if lo is None else (f"{lo:g} - {hi:g}  "
                                          + _coverage(lo, hi, spread[0], spread[-1]))
            print(f"{key:24s} {value:8.4f} " + " ".join(f"{v:8.4f}" for v in spread)
                  + f"   {real}")
        print()
    return EXIT_OK


def main(argv: list[str]) -> int:
    """Entry point of ``tode synth ...`` (argv after "synth"); returns the exit code."""
    if argv and argv[0] == "preview":
        args = build_preview_parser().parse_args(argv[1:])
        if args.limit < 1:
            raise InputError(f"--limit must be at least 1, got {args.limit}")
        from tode.synth.preview import write_contact_sheet

        path = write_contact_sheet(args.root, args.out, max_frames=args.limit)
        print(f"wrote {path}")
        return EXIT_OK
    if argv and argv[0] == "stats":
        return _stats(argv[1:])
    args = build_parser().parse_args(argv)
    width, height = parse_size(args.size)
    width = width if args.width is None else args.width  # the older --width / --height
    height = height if args.height is None else args.height
    from tode.synth.dataset import render_dataset

    s = render_dataset(args.out, frames=args.total_frames, width=width, height=height,
                       spp=args.spp, seed=args.seed, workers=args.workers, shard=args.shard,
                       views_per_scene=args.views, sensor=args.sensor,
                       progress=not args.no_progress, executor=args.executor)
    splits = ", ".join(f"{k} {v}" for k, v in s["samples"].items())
    print(f"synth: rendered {s['frames_rendered']} frames, skipped {s['frames_skipped']} "
          f"already on disk, in {s['seconds']:.1f} s ({s['seconds_per_frame']:.2f} s/frame "
          f"per worker); dataset now {s['scenes']} scenes, frames per split: {splits} "
          f"-> {s['out_dir']}")
    return EXIT_OK
