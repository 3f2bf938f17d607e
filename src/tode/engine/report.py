"""An HTML evaluation report: the metrics table and, per kept frame, a panel
RGB | raw | prediction(s) | GT | error map(s), depths on one colour scale for all frames and
errors on another."""

from __future__ import annotations

import html
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from tode import viz
from tode.engine.evaluate import TABLE_TITLES, FrameSample, format_table
from tode.fileio import write_text_atomic
from tode.metrics import METRIC_KEYS, get_protocol

#: the error colour scale's limit is this percentile of |error| over all kept frames
ERROR_PERCENTILE = 95.0
#: ... but never below this (metres), so a near-perfect frame does not look noisy
MIN_ERROR_SCALE_M = 0.005
PANEL_DIR = "panels"
#: small frames are enlarged (nearest, by an integer factor) to at least this height
MIN_TILE_HEIGHT_PX = 192
RAW_METHOD = "raw"


def error_scale(samples: Sequence[FrameSample]) -> float:
    """Shared limit (metres) of the signed error colour scale."""
    errors = [np.abs(s.pred - s.gt)[s.gt > 0] for s in samples]
    values = np.concatenate([e.ravel() for e in errors]) if errors else np.empty(0)
    if values.size == 0:
        return MIN_ERROR_SCALE_M
    return max(MIN_ERROR_SCALE_M, float(np.percentile(values, ERROR_PERCENTILE)))


def frame_panel(frames: Mapping[str, FrameSample], depth_lim: tuple[float, float],
                error_lim: float) -> np.ndarray:
    """RGB | raw | one prediction per method | GT | one signed error map per method.

    ``frames`` maps method names to the same frame as each method completed it. Depths
    use ``depth_lim`` (metres); errors (prediction - GT, metres, where GT is valid) use
    [-error_lim, error_lim]; missing values are black. Returns (H,W,3) uint8.
    """
    first = next(iter(frames.values()))
    lo, hi = depth_lim
    scale = -(-MIN_TILE_HEIGHT_PX // first.gt.shape[0])  # ceiling division
    images = [first.rgb, viz.colorize(first.raw, lo, hi)]
    titles = ["RGB", "raw depth"]
    for name, sample in frames.items():
        if name != RAW_METHOD:  # the raw floor's prediction is the raw tile already
            images.append(viz.colorize(sample.pred, lo, hi))
            titles.append(name)
    images.append(viz.colorize(first.gt, lo, hi))
    titles.append("ground truth")
    for name, sample in frames.items():
        err = np.where((sample.gt > 0) & (sample.pred > 0), sample.pred - sample.gt, np.nan)
        images.append(viz.error_colorize(err, error_lim))
        titles.append(f"{name} - GT")
    if scale > 1:
        images = [np.repeat(np.repeat(im, scale, axis=0), scale, axis=1) for im in images]
    return viz.panel(images, titles, colorbar=(lo, hi, "depth (m)"))


def write_report(out_dir: str | os.PathLike[str], summaries: Mapping[str, Mapping[str, float]],
                 samples: Mapping[str, Mapping[int, FrameSample]], protocol: str,
                 title: str = "tode evaluation", notes: Sequence[str] = ()) -> Path:
    """Write ``out_dir/report.html`` and its panels (``out_dir/panels/*.png``).

    Args:
        summaries: method -> its metrics summary (as ``evaluate`` returns it).
        samples: method -> {frame index: kept frame}; frames present for every method
            get a panel.
        protocol: the protocol the numbers were computed under.
        notes: extra lines shown under the table (e.g. what was trained).

    Returns:
        The HTML file's path.
    """
    out_dir = Path(out_dir)
    methods = list(samples)
    indices = sorted(set.intersection(*(set(s) for s in samples.values()))) if methods else []
    every = [samples[m][i] for m in methods for i in indices]
    depth_lim = viz.depth_range([s.gt for s in every])
    error_lim = error_scale(every)
    figures = []
    for i in indices:
        image = frame_panel({m: samples[m][i] for m in methods}, depth_lim, error_lim)
        name = f"{PANEL_DIR}/frame_{i:05d}.png"
        viz.save_png(out_dir / name, image)
        figures.append((name, samples[methods[0]][i].frame))
    proto = get_protocol(protocol)
    head = "".join(f"<th>{t}</th>" for t in ("method", *TABLE_TITLES, "frames", "empty frames"))
    body = []
    for name, s in summaries.items():
        cells = [f"{s[k]:.4f}" if k in ("rmse", "rel", "mae") else f"{s[k]:.2f}"
                 for k in METRIC_KEYS]
        cov = f" (coverage {s['coverage']:.1f}%)" if "coverage" in s else ""
        body.append(f"<tr><td>{html.escape(name)}{cov}</td>"
                    + "".join(f"<td>{c}</td>" for c in cells)
                    + f"<td>{int(s['frames'])}</td><td>{int(s['empty_frames'])}</td></tr>")
    notes_html = "".join(f"<p>{html.escape(n)}</p>" for n in notes)
    figures_html = "".join(
        f'<figure><img src="{html.escape(src)}" alt="{html.escape(frame)}">'
        f"<figcaption>frame {html.escape(frame)}</figcaption></figure>" for src, frame in figures)
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>body{{font-family:sans-serif;margin:2em}} table{{border-collapse:collapse}}
td,th{{border:1px solid #999;padding:4px 8px;text-align:right}} td:first-child{{text-align:left}}
img{{max-width:100%}} figure{{margin:1em 0}}</style></head><body>
<h1>{html.escape(title)}</h1>
<p>Masked metrics (transparent mask and valid ground truth), protocol <b>{proto.name}</b>
({html.escape(proto.source)}): computed at {proto.size[0]}x{proto.size[1]} with nearest
resizing, GT in [{proto.depth_range[0]:g}, {proto.depth_range[1]:g}] m. RMSE and MAE in
metres, REL a fraction, deltas in percent. Frames with no scored pixel are counted as empty
and left out of the means.</p>
<table><tr>{head}</tr>{''.join(body)}</table>{notes_html}
<h2>Frames</h2><p>Depths on one scale for every frame ({depth_lim[0]:.3f} to
{depth_lim[1]:.3f} m, black = missing); error maps are prediction minus GT on
[-{error_lim:.3f}, {error_lim:.3f}] m (blue = nearer than GT, red = farther).</p>
{figures_html}
<pre>{html.escape(format_table(summaries, protocol))}</pre>
</body></html>
"""
    path = out_dir / "report.html"
    write_text_atomic(path, page)
    return path
