"""How transparent objects look to the network: real captures beside renders at its input
size (issue #31: the renders' glass against photographs before more content).

The network sees a frame resized (area) to ``NET_SIZE``. At that size, for each frame with
a transparent mask, two statistics of the grey image (0-1), the mask eroded by one pixel
against the pixels more than ``OUTSIDE_GAP_PX`` pixels from it:
- ``detail``: the standard deviation of the Laplacian inside / outside (how much fine
  structure the transparent pixels carry: edges, streaks, what is seen through them);
- ``brightness``: the mean grey inside minus outside (darker or lighter than the scene).
The real D435 frame's mask is benchmarks/pretrained.py's (``d435_mask``), measured whole and
without its objects' tracking markers and labels (:func:`without_markers`); the D415
capture has no mask and is only drawn. Render frames are the ``val`` splits of the ``--data``
sets, grouped by whether every transparent object of the scene is a smooth dielectric
(``dielectric``, ``thindielectric``) or some are rough (``roughdielectric``).

    python benchmarks/glass_look.py --data ../data/photo320v7 ../data/photo320v8 \
        ../data/photo320v9 --out ../docs/images/glass-look.png

prints the statistics (median and p10-p90 over frames) and writes a picture: the real
frames (the D435 with its mask outlined) and the render frames with the most transparent
pixels, each at the network's size, enlarged ``ZOOM`` times by nearest neighbour.

    python benchmarks/glass_look.py --data ... --env-check 8 --seed 71

also renders (320x240, 4 spp, through the camera model) the first view of scenes 0, 25,
50, ... (``--env-check`` of them) of ``--seed`` twice, with the environment's strength as
drawn and times ``ENV_FACTOR``, and prints the medians of both statistics: whether a
brighter room makes the glass lighter than its surroundings.

    python benchmarks/glass_look.py --data ... --clear-check 12 --seed 71

does the same with the scenes' clear glass as drawn and made clean (:func:`clean_glass`:
no tint, no smudge, rough glass smooth; frosted glass and liquids as drawn): whether the
tints, smudges and rough glass are what makes the renders' glass darker and smoother
than the photograph's.

    python benchmarks/glass_look.py --data ... --denoise-check 6 --seed 71

renders the scenes' views as ``tode synth`` does (4 spp, denoised) and at
``REFERENCE_SPP`` samples per pixel without and with the denoiser: how much of the glass's
fine structure the few-sample denoised render keeps. Scenes without glass are skipped by
every check. ``--pair BEFORE AFTER --pair-out F`` draws two renders of the same scenes and
views (e.g. made before and after a renderer change) side by side.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np

ROOT = Path(__file__).resolve().parent
sys.path.insert(0, str(ROOT))

from pretrained import d435_mask  # noqa: E402

from tode.data.io import read_depth_png_units, read_mask, read_rgb  # noqa: E402
from tode.fileio import write_bytes_atomic  # noqa: E402

#: the network's input size (width, height), pixels: the bundled models'
NET_SIZE = (160, 120)
#: pixels between the mask and the "outside" pixels it is compared with
OUTSIDE_GAP_PX = 2
#: transparent pixels (after erosion) a frame needs to be measured
MIN_PIXELS = 30
#: enlargement of the picture's tiles, and its layout
ZOOM = 2
COLUMNS = 4
RENDER_TILES = 5
REAL = ROOT.parent / ".." / "shared" / "real"
SMOOTH = ("dielectric", "thindielectric")
#: ``--env-check``: the environment's strength is multiplied by this; scenes are this far
#: apart (the period of the `val` scenes of a set), rendered at this size and spp
ENV_FACTOR = 4.0
ENV_SCENE_STEP = 25
ENV_RENDER = (320, 240, 4)
#: ``--denoise-check``: samples per pixel of the near-converged renders it compares with
REFERENCE_SPP = 256
#: ``--pair``: frames in its picture
PAIR_ROWS = 3
OUTLINE_RGB = (255, 0, 0)
#: the real D435 frame's tracking markers and labels (yellow, printed): pixels of HSV
#: saturation and value above these (0-255), and this many pixels around them
MARKER_SATURATION = 80
MARKER_VALUE = 120
MARKER_MARGIN_PX = 4


def to_net(image: np.ndarray, interpolation: int = cv2.INTER_AREA) -> np.ndarray:
    """``image`` resized to the network's input size as the completer resizes colour."""
    return cv2.resize(image, NET_SIZE, interpolation=interpolation)


def look(rgb: np.ndarray, mask: np.ndarray) -> tuple[float, float] | None:
    """(detail, brightness) of an (H,W,3) uint8 RGB frame's (H,W) bool ``mask`` at the
    network's size, or None when the mask is too small there."""
    grey = to_net(cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)).astype(np.float32) / 255
    small = to_net(mask.astype(np.uint8), cv2.INTER_NEAREST)
    inside = cv2.erode(small, np.ones((3, 3), np.uint8)) > 0
    size = 2 * OUTSIDE_GAP_PX + 1
    outside = cv2.dilate(small, np.ones((size, size), np.uint8)) == 0
    if inside.sum() < MIN_PIXELS or not outside.any():
        return None
    lap = cv2.Laplacian(grey, cv2.CV_32F)
    return (float(lap[inside].std() / max(lap[outside].std(), 1e-6)),
            float(grey[inside].mean() - grey[outside].mean()))


def without_markers(rgb: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(H,W) bool: ``mask`` less its saturated, bright pixels (the TransCG objects' yellow
    tracking markers and labels) and ``MARKER_MARGIN_PX`` pixels around them."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    marker = ((hsv[..., 1] > MARKER_SATURATION) & (hsv[..., 2] > MARKER_VALUE)).astype(np.uint8)
    size = 2 * MARKER_MARGIN_PX + 1
    return mask & (cv2.dilate(marker, np.ones((size, size), np.uint8)) == 0)


def _write_png(path: Path, rgb: np.ndarray) -> None:
    """Write (H,W,3) uint8 RGB ``rgb`` to ``path`` as a PNG (atomically)."""
    ok, png = cv2.imencode(".png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR))
    if not ok:
        raise SystemExit(f"{path}: could not encode the picture")
    write_bytes_atomic(path, png.tobytes())


def _tile(rgb: np.ndarray, mask: np.ndarray | None = None) -> np.ndarray:
    small = to_net(rgb)
    if mask is not None:
        m = to_net(mask.astype(np.uint8), cv2.INTER_NEAREST)
        small[(m - cv2.erode(m, np.ones((3, 3), np.uint8))) > 0] = OUTLINE_RGB
    return cv2.resize(small, (NET_SIZE[0] * ZOOM, NET_SIZE[1] * ZOOM),
                      interpolation=cv2.INTER_NEAREST)


def render_frames(roots: list[Path]) -> list[tuple[str, Path]]:
    """(group, frame folder) of every frame of the ``val`` splits of ``roots``."""
    frames = []
    for root in roots:
        meta = json.loads((root / "metadata.json").read_text())
        for scene in meta["val"]:
            spec = json.loads((root / f"scene{scene}" / "metadata.json").read_text())
            kinds = {o["material_params"]["type"] for o in spec["objects"] if o["transparent"]}
            group = "smooth only" if kinds <= set(SMOOTH) else "some rough"
            frames += [(group, folder) for folder in sorted((root / f"scene{scene}").iterdir())
                       if folder.is_dir()]
    return frames


def _summary(values: list[tuple[float, float]]) -> str:
    a = np.array(values)
    detail, bright = a[:, 0], a[:, 1]
    return (f"detail {np.median(detail):.2f} (p10-p90 {np.percentile(detail, 10):.2f}-"
            f"{np.percentile(detail, 90):.2f}), brightness {np.median(bright):+.3f} "
            f"({np.percentile(bright, 10):+.3f} to {np.percentile(bright, 90):+.3f})")


def clean_glass(material: dict) -> dict:
    """A transparent object's material made clean: a clear glass (``finish`` "clear", rough
    or smooth) smooth and untinted without smudges, a thin plastic untinted; frosted glass
    and liquids unchanged."""
    if material.get("finish") not in ("clear", "thin_plastic"):
        return material
    clean = {k: v for k, v in material.items() if k not in ("smudge", "alpha")}
    if clean["type"] == "roughdielectric":
        clean["type"] = "dielectric"
    return clean | {"tint": [1.0, 1.0, 1.0]}


Render = Callable[[Any, Any, int], np.ndarray]


def _rendered(spec: Any, view: Any, seed: int, spp: int = ENV_RENDER[2],
              denoised: bool = True) -> np.ndarray:
    """(H,W,3) uint8 RGB of ``view`` of ``spec`` at ``ENV_RENDER``'s size, ``spp`` samples
    per pixel, through the camera model; with ``denoised`` as ``tode synth`` renders it
    (the denoiser), else the few fireflies clamped only."""
    from tode.synth import camera, render

    width, height, _ = ENV_RENDER
    renderer = render.SceneRenderer(spec, width, height)
    if denoised and spp == ENV_RENDER[2]:
        return renderer.render(view, spp, seed).rgb
    radiance, albedo, shading = renderer.guided_colour(view, spp, seed)
    glass = renderer.ground_truth(view)[2] > 0
    linear = (render.denoise(radiance, albedo, shading, glass) if denoised
              else render.clamp_fireflies(radiance))
    return camera.photograph(linear, camera.camera_rng(seed))


def _brighter_room(spec: Any, view: Any, seed: int) -> np.ndarray:
    return _rendered(dataclasses.replace(spec, env_strength=spec.env_strength * ENV_FACTOR),
                     view, seed)


def _clean_scene(spec: Any, view: Any, seed: int) -> np.ndarray:
    objects = [dataclasses.replace(o, material=clean_glass(o.material)) if o.transparent
               else o for o in spec.objects]
    return _rendered(dataclasses.replace(spec, objects=objects), view, seed)


def _converged(denoised: bool) -> Render:
    def rendered(spec: Any, view: Any, seed: int) -> np.ndarray:
        return _rendered(spec, view, seed, REFERENCE_SPP, denoised)
    return rendered


def variant_check(seed: int, scenes_count: int, variants: dict[str, Render]) -> None:
    """Print the statistics of ``scenes_count`` renders of each scene as drawn and as each of
    ``variants`` (name -> the view rendered otherwise) renders it (the same view, sampler
    seed and camera)."""
    from tode.synth import render
    from tode.synth import scene as scenes

    render.ensure_variant()
    changes: dict[str, Render] = {"as drawn": _rendered, **variants}
    values: dict[str, list[tuple[float, float]]] = {name: [] for name in changes}
    for index in range(0, scenes_count * ENV_SCENE_STEP, ENV_SCENE_STEP):
        spec = scenes.sample_scene(seed, index)
        if not any(o.transparent for o in spec.objects):
            continue
        view = scenes.sample_view(seed, spec, 2 * index)
        glass = render.SceneRenderer(spec, *ENV_RENDER[:2]).ground_truth(view)[2] > 0
        for name, change in changes.items():
            value = look(change(spec, view, scenes.render_seed(seed, index)), glass)
            if value is not None:
                values[name].append(value)
    for name, measured in values.items():
        print(f"{name} ({len(measured)} renders of seed {seed}): {_summary(measured)}")


def pair_picture(before: Path, after: Path, out: Path, rows: int = PAIR_ROWS) -> None:
    """Write ``out``: the ``rows`` val frames of ``after`` with the most transparent pixels,
    each beside the same frame of ``before`` (two renders of the same scenes and views), at
    the network's size, enlarged ``ZOOM`` times: before on the left."""
    ranked = []
    for _, folder in render_frames([after]):
        ranked.append((float(read_mask(folder / "depth1-gt-mask.png", "01").mean()), folder))
    ranked.sort(key=lambda t: -t[0])
    lines = []
    for _, folder in ranked[:rows]:
        twin = before / folder.relative_to(after)
        lines.append(np.hstack([_tile(read_rgb(twin / "rgb1.png")),
                                _tile(read_rgb(folder / "rgb1.png"))]))
    _write_png(out, np.vstack(lines))
    print(f"pair picture: {out}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--data", nargs="+", type=Path, required=True,
                   help="tode synth sets whose val splits are measured")
    p.add_argument("--out", type=Path, default=Path("glass-look.png"))
    p.add_argument("--env-check", type=int, default=0, metavar="N",
                   help="also render N scenes with the environment as drawn and x4")
    p.add_argument("--clear-check", type=int, default=0, metavar="N",
                   help="also render N scenes with their glass as drawn and made clean")
    p.add_argument("--denoise-check", type=int, default=0, metavar="N",
                   help=f"also render N scenes at {ENV_RENDER[2]} spp denoised (as tode synth "
                   f"does) and at {REFERENCE_SPP} spp without and with the denoiser")
    p.add_argument("--seed", type=int, default=71,
                   help="the scenes of --env-check, --clear-check and --denoise-check")
    p.add_argument("--pair", nargs=2, type=Path, metavar=("BEFORE", "AFTER"),
                   help="two renders of the same scenes: a picture of their glass side by side")
    p.add_argument("--pair-out", type=Path, default=Path("glass-pair.png"))
    args = p.parse_args()
    d435, d415 = REAL / "transcg-collector-d435", REAL / "d415-xiaomeng"
    rgb = read_rgb(d435 / "rgb.png")
    mask = d435_mask(read_depth_png_units(d435 / "depth.png"),
                     read_depth_png_units(d435 / "depth-gt.png"))
    real = look(rgb, mask)
    if real is None:
        raise SystemExit(f"{d435}: its transparent mask is too small at {NET_SIZE}")
    print(f"real D435 (1 frame): detail {real[0]:.2f}, brightness {real[1]:+.3f}")
    glass = without_markers(rgb, mask)
    bare = look(rgb, glass)
    if bare is not None:
        print(f"real D435, its markers and labels left out ({glass.sum()} of {mask.sum()} "
              f"mask pixels): detail {bare[0]:.2f}, brightness {bare[1]:+.3f}")
    tiles = [_tile(rgb), _tile(rgb, mask), _tile(read_rgb(d415 / "rgb.png"))]
    groups: dict[str, list[tuple[float, float]]] = {}
    ranked = []
    for group, folder in render_frames(args.data):
        frame_mask = read_mask(folder / "depth1-gt-mask.png", "01")
        value = look(read_rgb(folder / "rgb1.png"), frame_mask)
        if value is not None:
            groups.setdefault(group, []).append(value)
            ranked.append((float(frame_mask.mean()), folder))
    for group, values in sorted(groups.items()):
        print(f"renders, {group} ({len(values)} frames): {_summary(values)}")
    print(f"renders, all ({sum(map(len, groups.values()))} frames): "
          f"{_summary([v for vs in groups.values() for v in vs])}")
    ranked.sort(key=lambda t: -t[0])
    tiles += [_tile(read_rgb(folder / "rgb1.png")) for _, folder in ranked[:RENDER_TILES]]
    tiles += [np.zeros_like(tiles[0])] * (-len(tiles) % COLUMNS)
    grid = np.vstack([np.hstack(tiles[i:i + COLUMNS]) for i in range(0, len(tiles), COLUMNS)])
    _write_png(args.out, grid)
    print(f"picture: {args.out}")
    if args.pair:
        pair_picture(*args.pair, args.pair_out)
    if args.env_check:
        variant_check(args.seed, args.env_check, {f"environment x{ENV_FACTOR:g}": _brighter_room})
    if args.clear_check:
        variant_check(args.seed, args.clear_check, {"clean glass": _clean_scene})
    if args.denoise_check:
        variant_check(args.seed, args.denoise_check,
                      {f"{REFERENCE_SPP} spp, not denoised": _converged(False),
                       f"{REFERENCE_SPP} spp, denoised": _converged(True)})


if __name__ == "__main__":
    main()
