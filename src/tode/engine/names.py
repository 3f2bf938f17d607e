"""Names of the engine that configs and command lines check, without importing torch."""

from __future__ import annotations

#: the non-learned fills of :mod:`tode.engine.fills` (``tode eval --model``)
FILLS = ("raw", "nearest", "inpaint")
