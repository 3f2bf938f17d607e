"""Synthetic transparent-object RGB-D data: Mitsuba 3 renders + a D435-like sensor model.

``render_dataset`` writes a dataset in the TransCG layout (see docs/synth.md); the
submodules hold the pieces: ``shapes`` (procedural meshes), ``textures``, ``materials``,
``scene`` (random scenes and views from a seed), ``render`` (Mitsuba, imported only when
rendering), ``sensor`` (raw depth model), ``dataset`` (layout, sharding, resume),
``preview`` (contact sheet). Both names below are imported on first use, so
``tode synth --help`` stays fast.
"""

from __future__ import annotations

from typing import Any

__all__ = ["index_dataset", "render_dataset"]

#: samples per pixel of the colour image by default (``tode synth --spp``): the denoiser
#: leaves no Monte Carlo noise from 4 on (docs/synth.md, "Photographic colour"), at a
#: quarter of 16's cost
DEFAULT_SPP = 4


def __getattr__(name: str) -> Any:
    if name in __all__:
        from tode.synth import dataset

        return getattr(dataset, name)
    raise AttributeError(f"module 'tode.synth' has no attribute {name!r}")
