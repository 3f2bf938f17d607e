"""``tode synth``: render a synthetic dataset; ``tode synth preview``: a contact sheet;
``tode synth stats``: the sensor statistics of a dataset against the real D435 ranges."""

from __future__ import annotations

import argparse

from tode.cli_args import EXIT_OK
from tode.errors import InputError


def _shard(text: str) -> tuple[int, int]:
    try:
        i, n = (int(x) for x in text.split("/"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"shard must look like i/N (e.g. 0/4), got {text!r}"
                                         ) from None
    if n < 1 or not 0 <= i < n:
        raise argparse.ArgumentTypeError(f"shard {text!r}: need 0 <= i < N")
    return i, n


#: the profile names (as tode.synth.profiles.SENSOR_CHOICES, which a test holds equal),
#: listed here so that ``tode synth --help`` does not import the renderer
SENSOR_CHOICES = ("d435", "d415", "l515", "heuristic", "mix")


def _render_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="tode synth",
        description="Render synthetic RGB-D frames of transparent objects (Mitsuba 3) with the "
                    "raw depth of a simulated camera (--sensor), in the TransCG layout. "
                    "'tode synth preview DIR --out sheet.png' draws a contact sheet; 'tode "
                    "synth stats DIR' prints the raw depth's statistics per sensor profile.")
    p.add_argument("--out", required=True, help="dataset folder (new, empty, or a dataset "
                   "made with the same settings, which is then completed)")
    p.add_argument("--frames", type=int, required=True, help="frames in the whole dataset")
    p.add_argument("--width", type=int, default=320, help="image width, pixels")
    p.add_argument("--height", type=int, default=240, help="image height, pixels")
    p.add_argument("--spp", type=int, default=16, help="samples per pixel of the colour image")
    p.add_argument("--seed", type=int, default=0, help="dataset seed")
    p.add_argument("--workers", type=int, default=1, help="parallel processes (one core each)")
    p.add_argument("--views", type=int, default=4, help="camera views per scene")
    p.add_argument("--shard", type=_shard, default=(0, 1), metavar="i/N",
                   help="render only share i (0-based) of N, e.g. a job-array task")
    p.add_argument("--sensor", default="heuristic", choices=SENSOR_CHOICES,
                   help="depth-sensor profile: d435 / d415 (active stereo simulated "
                   "physically), l515 (time of flight), heuristic (the statistical D435-like "
                   "model), mix (one drawn per scene; what the bundled model trains on). "
                   "Default: heuristic")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    return p


def _preview_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="tode synth preview",
                                description="Contact sheet: RGB, raw, GT depth, mask per frame.")
    p.add_argument("root", help="dataset folder")
    p.add_argument("--out", required=True, help="PNG to write")
    p.add_argument("--frames", type=int, default=8, help="frames shown at most")
    return p


def _stats(argv: list[str]) -> int:
    p = argparse.ArgumentParser(prog="tode synth stats",
                                description="Raw-vs-GT depth statistics of a dataset next to "
                                            "the ranges of a real D435 on transparent objects.")
    p.add_argument("root", help="dataset folder (TransCG layout)")
    p.add_argument("--max-frames", type=int, default=1000,
                   help="frames read at most per profile (default 1000)")
    args = p.parse_args(argv)
    from tode.synth.sensor import REAL_RANGES, dataset_statistics

    for profile, stats in dataset_statistics(args.root, args.max_frames).items():
        real_name, ranges = REAL_RANGES[profile]
        print(f"{int(stats.pop('frames'))} frames of {args.root}, sensor profile {profile}")
        print(f"{'statistic':28s} {'measured':>9s}   {real_name}")
        for key, value in stats.items():
            lo, hi = ranges.get(key, (None, None))
            real = f"{lo:g} - {hi:g}" if lo is not None else ""
            flag = "" if lo is None else ("  ok" if lo <= value <= hi else "  OUTSIDE")
            print(f"{key:28s} {value:9.4f}   {real}{flag}")
        print()
    return EXIT_OK


def main(argv: list[str]) -> int:
    """Entry point of ``tode synth ...`` (argv after "synth"); returns the exit code."""
    if argv and argv[0] == "preview":
        args = _preview_parser().parse_args(argv[1:])
        if args.frames < 1:
            raise InputError(f"--frames must be at least 1, got {args.frames}")
        from tode.synth.preview import write_contact_sheet

        path = write_contact_sheet(args.root, args.out, max_frames=args.frames)
        print(f"wrote {path}")
        return EXIT_OK
    if argv and argv[0] == "stats":
        return _stats(argv[1:])
    args = _render_parser().parse_args(argv)
    from tode.synth.dataset import render_dataset

    s = render_dataset(args.out, frames=args.frames, width=args.width, height=args.height,
                       spp=args.spp, seed=args.seed, workers=args.workers, shard=args.shard,
                       views_per_scene=args.views, sensor=args.sensor,
                       progress=not args.quiet)
    splits = ", ".join(f"{k} {v}" for k, v in s["samples"].items())
    print(f"synth: rendered {s['frames_rendered']} frames, skipped {s['frames_skipped']} "
          f"already on disk, in {s['seconds']:.1f} s ({s['seconds_per_frame']:.2f} s/frame "
          f"per worker); dataset now {s['scenes']} scenes, frames per split: {splits} "
          f"-> {s['out_dir']}")
    return EXIT_OK
