"""The heads of a network, declared once, and the one reading of them.

Every network declares its heads in its class, as ``heads`` (:data:`DEPTH_ONLY`, or
:func:`heads_for` of its ``mask_head`` option: a network with the transparency head takes
that option, :data:`~tode.names.MASK_HEAD_OPTION`, so that its model config says it too).
Whatever asks whether something has the transparency head asks :func:`has_mask_head`: of
a network, a runner (its ``mask_head``, the :class:`~tode.deploy.runners.Runner`
interface) or a model config (a checkpoint's, read without building the network). No torch
here, so configs and command lines ask without importing it.
"""

from __future__ import annotations

from collections.abc import Mapping

from tode.names import MASK_HEAD_OPTION

#: the depth head: (N,1,H,W) metres, channel 0 of every network's output
DEPTH_HEAD = "depth"
#: the transparency head: (N,1,H,W) logit of the probability of a transparent object,
#: channel 1 of the output of a network that has it
MASK_HEAD = "mask"
#: the heads of a network without the transparency head, and of one with it
DEPTH_ONLY = (DEPTH_HEAD,)
DEPTH_AND_MASK = (DEPTH_HEAD, MASK_HEAD)


def heads_for(mask_head: bool) -> tuple[str, ...]:
    """The heads of a network built with (``mask_head``) or without the transparency
    head."""
    return DEPTH_AND_MASK if mask_head else DEPTH_ONLY


def heads_of(source: object) -> tuple[str, ...]:
    """The heads of ``source``: a model config (a mapping: its ``mask_head`` option), a
    network (its declared ``heads``) or a runner (its ``mask_head``); depth only for an
    object that declares neither."""
    if isinstance(source, Mapping):
        return heads_for(bool(source.get(MASK_HEAD_OPTION, False)))
    declared = getattr(source, "heads", None)
    if declared is not None:
        return tuple(declared)
    return heads_for(bool(getattr(source, MASK_HEAD_OPTION, False)))


def has_mask_head(source: object) -> bool:
    """Whether ``source`` (see :func:`heads_of`) has the transparency head: a network that
    outputs (N,2,H,W), depth and the transparency logit, rather than (N,1,H,W) depth."""
    return MASK_HEAD in heads_of(source)
