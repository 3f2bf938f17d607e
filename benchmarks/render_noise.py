"""Flat-region noise of real captures and of synthetic renders (issue #31).

The statistic (``flat_noise``): the image in grey 8-bit units, resized to ``WIDTH`` pixels
wide (the rendered size; real frames are larger), minus a Gaussian blur of it (sigma
``HIGHPASS_SIGMA_PX``); the standard deviation of that residual in each 8x8 patch, over
the ``FLAT_SHARE`` of patches with the lowest gradient (of the blurred image, so that noise
does not decide which patches are flat); the median over those patches. Texture-free
regions of a photo carry only sensor noise and JPEG residue there; a Monte Carlo render
carries its sampling noise.

    python benchmarks/render_noise.py --spp 1 2 4 8 16 --frames 4

prints the statistic of the real frames (``../shared/real/*/rgb.png``) and, per spp, of the
raw render (plain auto exposure, no denoiser), the denoised render (same encoding) and the
camera model's photo, with the seconds per colour pass and per denoise.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import cv2
import numpy as np

#: the images are compared at this width (pixels): the rendered size of ``tode synth``
WIDTH = 320
HEIGHT = 240
HIGHPASS_SIGMA_PX = 1.5
#: the flat patches: this share of all 8x8 patches, lowest gradient first
FLAT_SHARE = 0.2
PATCH = 8
REAL = Path(__file__).resolve().parents[1] / ".." / "shared" / "real"


def flat_noise(rgb8: np.ndarray, width: int = WIDTH) -> float:
    """The flat-region noise statistic (8-bit grey levels) of an (H,W,3) uint8 RGB image."""
    grey = cv2.cvtColor(rgb8, cv2.COLOR_RGB2GRAY).astype(np.float32)
    if grey.shape[1] != width:
        height = round(grey.shape[0] * width / grey.shape[1])
        grey = cv2.resize(grey, (width, height), interpolation=cv2.INTER_AREA)
    smooth = cv2.GaussianBlur(grey, (0, 0), HIGHPASS_SIGMA_PX)
    residual = grey - smooth
    gx = cv2.Sobel(cv2.GaussianBlur(grey, (0, 0), 3.0), cv2.CV_32F, 1, 0)
    gy = cv2.Sobel(cv2.GaussianBlur(grey, (0, 0), 3.0), cv2.CV_32F, 0, 1)
    grad = np.hypot(gx, gy)
    h, w = (s // PATCH * PATCH for s in grey.shape)

    def patches(a: np.ndarray) -> np.ndarray:
        return a[:h, :w].reshape(h // PATCH, PATCH, w // PATCH, PATCH).swapaxes(1, 2).reshape(
            -1, PATCH * PATCH)

    flat = np.argsort(patches(grad).mean(axis=1))[:max(1, int(FLAT_SHARE * h * w / PATCH ** 2))]
    return float(np.median(patches(residual)[flat].std(axis=1)))


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--spp", type=int, nargs="+", default=[1, 2, 4, 8, 16])
    p.add_argument("--frames", type=int, default=4)
    p.add_argument("--seed", type=int, default=3)
    args = p.parse_args()
    for path in sorted(REAL.glob("*/rgb.png")):
        rgb = cv2.cvtColor(cv2.imread(str(path)), cv2.COLOR_BGR2RGB)
        print(f"real {path.parent.name:24s} {rgb.shape[1]}x{rgb.shape[0]}: "
              f"flat noise {flat_noise(rgb):.2f} (at {WIDTH} wide), "
              f"{flat_noise(rgb, rgb.shape[1]):.2f} (native)")

    from tode.synth import camera, render
    from tode.synth import scene as scenes

    render.ensure_variant()
    render.set_single_thread()
    rows: dict[int, list[tuple[float, float, float, float, float]]] = {s: [] for s in args.spp}
    for k in range(args.frames):
        spec = scenes.sample_scene(args.seed, k)
        view = scenes.sample_view(args.seed, spec, k)
        r = render.SceneRenderer(spec, WIDTH, HEIGHT)
        _, _, instance, _ = r.ground_truth(view)
        seed = scenes.render_seed(args.seed, k)
        for spp in args.spp:
            t0 = time.perf_counter()
            radiance, albedo, normal = r.guided_colour(view, spp, seed)
            t1 = time.perf_counter()
            clean = render.denoise(radiance, albedo, normal, instance > 0)
            t2 = time.perf_counter()
            photo = camera.photograph(clean, camera.camera_rng(seed))
            rows[spp].append((flat_noise(render.to_srgb8(radiance)),
                              flat_noise(render.to_srgb8(clean)), flat_noise(photo),
                              t1 - t0, t2 - t1))
    print(f"renders {WIDTH}x{HEIGHT}, {args.frames} frames (seed {args.seed}), medians:")
    print("  spp   raw  denoised  camera   colour s  denoise s")
    for spp, vals in rows.items():
        m = np.median(np.array(vals), axis=0)
        print(f"  {spp:3d} {m[0]:5.2f} {m[1]:9.2f} {m[2]:7.2f} {m[3]:10.2f} {m[4]:10.2f}")


if __name__ == "__main__":
    main()
