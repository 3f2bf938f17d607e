"""An HTML evaluation report: the metrics table and, per kept frame, a panel
RGB | raw | prediction(s) | GT | error map(s) [| mask | predicted mask(s)], drawn with
:mod:`tode.viz`: depths on the frame's own scale (:func:`tode.viz.frame_depth_range` of
its GT), errors on the fixed symmetric :data:`tode.viz.ERROR_RANGE_M`, and for a network
with a transparency head the dataset's mask and the predicted probability of
transparency in grey (black 0, white 1)."""

from __future__ import annotations

import html
import os
from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np

from tode import viz
from tode.engine.evaluate import (
    MASK_TITLES,
    TABLE_TITLES,
    FrameSample,
    format_table,
    mask_table_header,
)
from tode.fileio import write_text_atomic
from tode.metrics import MASK_KEYS, METRIC_KEYS, get_protocol

PANEL_DIR = "panels"
#: small frames are enlarged (nearest, by an integer factor) to at least this height
MIN_TILE_HEIGHT_PX = 192
RAW_METHOD = "raw"
CM_PER_M = 100
#: grey level of probability 1 (and of the dataset's mask) in the mask tiles
GREY_MAX = viz.PROBABILITY_GREY_MAX


def error_title(name: str, error_lim: float) -> str:
    """Title of a method's error tile, stating the error scale, e.g. "tode - GT, ±5 cm"."""
    return f"{name} - GT, ±{error_lim * CM_PER_M:g} cm"


def probability_tile(prob: np.ndarray) -> np.ndarray:
    """(H,W) probabilities (or a bool mask) -> (H,W) uint8 grey, 0 black to 1 white
    (:func:`tode.viz.probability_grey`)."""
    return viz.probability_grey(prob)


def frame_panel(frames: Mapping[str, FrameSample],
                error_lim: float = viz.ERROR_RANGE_M) -> np.ndarray:
    """RGB | raw | one prediction per method | GT | one signed error map per method, then,
    when a method predicts a transparency mask (``prob``), the dataset's mask and each such
    method's probability map (grey, black 0 to white 1).

    ``frames`` maps method names to the same frame as each method completed it. Depths
    (metres) use the frame's own scale, :func:`tode.viz.frame_depth_range` of its GT, shown
    in the colour bar; missing depth is black. Errors (prediction - GT, metres) use
    [-error_lim, error_lim], stated in the tiles' titles: black where the GT is invalid,
    :data:`tode.viz.NO_PREDICTION_RGB` where the GT is valid and the prediction <= 0.
    Returns (H,W,3) uint8.
    """
    first = next(iter(frames.values()))
    lo, hi = viz.frame_depth_range(first.gt)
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
        images.append(viz.depth_error_colorize(sample.pred, sample.gt, error_lim))
        titles.append(error_title(name, error_lim))
    masked = {name: sample.prob for name, sample in frames.items() if sample.prob is not None}
    if masked:
        images.append(probability_tile(first.mask))
        titles.append("transparent mask")
        for name, prob in masked.items():
            images.append(probability_tile(prob))
            titles.append(f"{name} P(transparent)")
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
    figures = []
    for i in indices:
        image = frame_panel({m: samples[m][i] for m in methods})
        name = f"{PANEL_DIR}/frame_{i:05d}.png"
        viz.save_png(out_dir / name, image)
        figures.append((name, samples[methods[0]][i].frame))
    proto = get_protocol(protocol)
    low, high = viz.FRAME_RANGE_PERCENTILES
    error_lim = viz.ERROR_RANGE_M
    head = "".join(f"<th>{t}</th>" for t in ("method", *TABLE_TITLES, "frames", "empty frames"))
    body = []
    for name, s in summaries.items():
        cells = [f"{s[k]:.4f}" if k in ("rmse", "rel", "mae") else f"{s[k]:.2f}"
                 for k in METRIC_KEYS]
        cov = f" (coverage {s['coverage']:.1f}%)" if "coverage" in s else ""
        body.append(f"<tr><td>{html.escape(name)}{cov}</td>"
                    + "".join(f"<td>{c}</td>" for c in cells)
                    + f"<td>{int(s['frames'])}</td><td>{int(s['empty_frames'])}</td></tr>")
    masks = {name: s for name, s in summaries.items() if MASK_KEYS[0] in s}
    mask_html = ""
    if masks:
        mask_head = "".join(f"<th>{t}</th>" for t in ("method", *MASK_TITLES))
        mask_rows = "".join(f"<tr><td>{html.escape(name)}</td>"
                            + "".join(f"<td>{s[k]:.4f}</td>" for k in MASK_KEYS) + "</tr>"
                            for name, s in masks.items())
        mask_html = (f"<p>{html.escape(mask_table_header(protocol))}.</p>"
                     f"<table><tr>{mask_head}</tr>{mask_rows}</table>")
    has_prob = any(sample.prob is not None for s in samples.values() for sample in s.values())
    prob_html = (" The last tiles are the dataset's transparent mask and each network's "
                 "predicted probability of transparency, in grey from black (0) to white (1)."
                 if has_prob else "")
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
<table><tr>{head}</tr>{''.join(body)}</table>{mask_html}{notes_html}
<h2>Frames</h2><p>Depths on each frame's own scale, percentiles {low:g} to {high:g} of
its valid GT (the colour bar under each panel; black = missing); error maps
are prediction minus GT on the fixed [-{error_lim:g}, {error_lim:g}] m for every frame
(blue = nearer than GT, red = farther, black = no valid GT, magenta = GT valid but no
predicted depth).{prob_html}</p>
{figures_html}
<pre>{html.escape(format_table(summaries, protocol))}</pre>
</body></html>
"""
    path = out_dir / "report.html"
    write_text_atomic(path, page)
    return path
