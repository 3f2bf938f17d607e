"""Side-by-side picture of new ``tode synth`` renders and the two real captures
(docs/images/synth-vs-real.png, issue #31).

    python benchmarks/synth_vs_real.py --frames 6 --spp 4 --out docs/images/synth-vs-real.png

Top row: the real D435 and D415 colour frames (``../shared/real``); below, ``--frames``
renders at 320x240 through the camera model, frame k of scene k (seed ``--seed``). Every
tile is 320x180 (real frames resized, renders centre-cropped from 4:3 to 16:9).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np
from render_noise import HEIGHT, REAL, WIDTH

TILE = (320, 180)
COLUMNS = 2


def _tile(rgb: np.ndarray) -> np.ndarray:
    """``rgb`` (H,W,3) centre-cropped to the tile's aspect and resized to ``TILE``."""
    h, w = rgb.shape[:2]
    crop_h = min(h, round(w * TILE[1] / TILE[0]))
    top = (h - crop_h) // 2
    return cv2.resize(rgb[top:top + crop_h], TILE, interpolation=cv2.INTER_AREA)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--frames", type=int, default=6)
    p.add_argument("--spp", type=int, default=4)
    p.add_argument("--seed", type=int, default=3)
    p.add_argument("--out", default="docs/images/synth-vs-real.png")
    args = p.parse_args()
    from tode.synth import render
    from tode.synth import scene as scenes

    render.ensure_variant()
    tiles = [_tile(cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB))
             for path in sorted(REAL.glob("*/rgb.png"), reverse=True)]
    for k in range(args.frames):
        spec = scenes.sample_scene(args.seed, k)
        view = scenes.sample_view(args.seed, spec, k)
        res = render.SceneRenderer(spec, WIDTH, HEIGHT).render(
            view, args.spp, scenes.render_seed(args.seed, k))
        tiles.append(_tile(res.rgb))
    rows = [np.concatenate(tiles[i:i + COLUMNS], axis=1) for i in range(0, len(tiles), COLUMNS)
            if len(tiles[i:i + COLUMNS]) == COLUMNS]
    sheet = np.concatenate(rows, axis=0)
    sheet[TILE[1] - 1:TILE[1] + 1] = 255  # a white line under the real row
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(args.out, cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR))
    print(f"wrote {args.out}: real (top row), then {args.frames} renders at {args.spp} spp")


if __name__ == "__main__":
    main()
