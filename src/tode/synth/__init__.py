"""Synthetic transparent-object RGB-D data: Mitsuba 3 renders + a D435-like sensor model.

``render_dataset`` writes a dataset in the TransCG layout (see docs/synth.md); the
submodules hold the pieces: ``shapes`` (procedural meshes), ``textures``, ``materials``,
``scene`` (random scenes and views from a seed), ``render`` (Mitsuba, imported only when
rendering), ``sensor`` (raw depth model), ``dataset`` (layout, sharding, resume),
``preview`` (contact sheet).
"""

from __future__ import annotations

from tode.synth.dataset import index_dataset, render_dataset

__all__ = ["index_dataset", "render_dataset"]
