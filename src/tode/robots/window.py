"""The live window of ``tode live``: colour | raw depth | completed depth | mask.

A Tk window (Python's own ``tkinter`` with Pillow's ``ImageTk``): tode pins
``opencv-python-headless``, which has no windows of its own. The two depth tiles share one
colour scale (turbo, near = blue; black = missing); the mask tile is the transparency
probability in grey, or says that the model has none. Closing the window, ``q`` or Esc
ends the run.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from tode.errors import InputError
from tode.robots.frames import completion_mask

if TYPE_CHECKING:
    from tode.deploy.loop import SourceFrame

#: the window is at most this wide (pixels); tiles are shrunk to fit
WINDOW_MAX_WIDTH = 1600
TITLES = ("colour", "raw depth", "completed", "mask")
TITLE_SCALE = 0.6
TITLE_MARGIN_PX = 20
TITLE_RGB = (255, 255, 255)
NO_MASK_GREY = 64


def _tile_title(tile: np.ndarray, title: str) -> np.ndarray:
    import cv2

    tile = np.ascontiguousarray(tile)
    cv2.putText(tile, title, (8, TITLE_MARGIN_PX), cv2.FONT_HERSHEY_SIMPLEX, TITLE_SCALE,
                TITLE_RGB, 1, cv2.LINE_AA)
    return tile


def live_panel(rgb: np.ndarray, completion: Any, max_width: int = WINDOW_MAX_WIDTH
               ) -> np.ndarray:
    """The four tiles side by side as (h, 4w, 3) uint8 RGB, each shrunk to fit
    ``max_width`` in all."""
    import cv2

    from tode import viz

    lo, hi = viz.depth_range([completion.raw, completion.depth])
    mask = completion_mask(completion)
    height, width = completion.depth.shape
    mask_tile = (np.full((height, width, 3), NO_MASK_GREY, np.uint8) if mask is None
                 else np.repeat(mask[..., None], 3, axis=2))
    tiles = [rgb, viz.colorize(completion.raw, lo, hi), viz.colorize(completion.depth, lo, hi),
             mask_tile]
    factor = min(1.0, max_width / (len(tiles) * width))
    if factor < 1.0:
        size = (max(1, round(width * factor)), max(1, round(height * factor)))
        tiles = [cv2.resize(t, size, interpolation=cv2.INTER_AREA) for t in tiles]
    titles = list(TITLES)
    if mask is None:
        titles[-1] = "mask: none (no mask head)"
    return np.hstack([_tile_title(t, name) for t, name in zip(tiles, titles, strict=True)])


class LiveWindow:
    """A window that shows each completed frame (a :class:`~tode.deploy.loop.Sink`);
    :attr:`closed` turns True when the user closes it."""

    stage = "window"

    def __init__(self, title: str = "tode live") -> None:
        try:
            import tkinter

            from PIL import ImageTk
        except ImportError as err:
            raise InputError(f"the window needs tkinter and Pillow's ImageTk ({err}); "
                             "give --no-window") from None
        try:
            self.root = tkinter.Tk()
        except tkinter.TclError as err:
            raise InputError(f"no display for the window ({err}); give --no-window"
                             ) from None
        self.image_tk = ImageTk
        self.root.title(title)
        self.label = tkinter.Label(self.root)
        self.label.pack()
        self.closed = False
        self.root.protocol("WM_DELETE_WINDOW", self._on_close)
        for key in ("q", "<Escape>"):
            self.root.bind(key, lambda _event: self._on_close())
        self._photo: Any = None

    def _on_close(self) -> None:
        self.closed = True

    def write(self, frame: SourceFrame, completion: Any) -> None:
        """Show the frame and handle the window's events."""
        from PIL import Image

        if self.closed:
            return
        self._photo = self.image_tk.PhotoImage(Image.fromarray(live_panel(frame.rgb,
                                                                          completion)))
        self.label.configure(image=self._photo)
        self.root.update()

    def close(self) -> None:
        """Close the window."""
        self.root.destroy()

    def discard(self) -> None:
        """Close the window (it leaves nothing behind)."""
        self.close()
