"""Names that configs and command lines check, defined here without torch and imported by
the torch modules that implement them (packages keep theirs in their own ``names``
module, e.g. :mod:`tode.engine.names`)."""

from __future__ import annotations

from typing import Literal, get_args

#: the depth term of :class:`tode.losses.TodeLoss`: mean L1 (the authors' configs), mean L2
#: (the paper) or each image's RMSE averaged over the batch
DepthLoss = Literal["l1", "l2", "rmse"]
DEPTH_LOSSES: tuple[str, ...] = get_args(DepthLoss)

#: the model option that adds TODE-Trans's transparency head (:class:`tode.models.TodeTrans`)
MASK_HEAD_OPTION = "mask_head"
