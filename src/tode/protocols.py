"""The evaluation protocols: how each published table computes its numbers (resolution,
GT depth range, empty frames). Torch-free, so configs and command lines check protocol
names without importing torch; :mod:`tode.metrics` computes the numbers.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass(frozen=True)
class Protocol:
    """How a published table computes its numbers.

    Attributes:
        name: protocol name.
        size: (width, height) in pixels the metrics are computed at.
        depth_range: GT depths (metres) outside [lo, hi] are excluded; GT must also be > 0.
        source: whose code defines it.
        score_empty: frames with an empty pixel set count in the means as error 0 and
            delta 0% (the authors' code), instead of being left out.
    """

    name: str
    size: tuple[int, int]
    depth_range: tuple[float, float]
    source: str
    score_empty: bool = False


PROTOCOLS: dict[str, Protocol] = {
    "transcg": Protocol("transcg", (320, 240), (0.3, 1.5), "TransCG / DFNet paper code"),
    "cleargrasp": Protocol("cleargrasp", (256, 144), (0.0, math.inf), "ClearGrasp and LIDF"),
    "tode": Protocol("tode", (256, 144), (0.0, 10.0), "the TODE-Trans authors' code",
                     score_empty=True),
}


def get_protocol(name: str) -> Protocol:
    """The :class:`Protocol` called ``name``; ValueError listing the known ones otherwise."""
    if name not in PROTOCOLS:
        raise ValueError(f"unknown protocol {name!r}; choose from {', '.join(PROTOCOLS)}")
    return PROTOCOLS[name]


