"""Names that several parts of tode share, defined once here without torch: what configs
and command lines check, imported by the torch modules that implement it, and the keys of
our files' metadata."""

from __future__ import annotations

from typing import Literal, get_args

#: the depth term of :class:`tode.losses.TodeLoss`: mean L1 (the authors' configs), mean L2
#: (the paper) or each image's RMSE averaged over the batch
DepthLoss = Literal["l1", "l2", "rmse"]
DEPTH_LOSSES: tuple[str, ...] = get_args(DepthLoss)

#: the model option that adds TODE-Trans's transparency head (:class:`tode.models.TodeTrans`)
MASK_HEAD_OPTION = "mask_head"
#: the option of what that head reads (``tode.models.tode_trans.MASK_HEAD_INPUTS``)
MASK_HEAD_INPUTS_OPTION = "mask_head_inputs"

#: the TransCG reader's ``mask_policy``: "reference", TransCG's training rule (gt-mask AND
#: valid GT in cluttered scenes, every valid GT pixel in isolated ones; the default), or
#: "objects", the annotated objects' mask as stored (what a transparency head must learn)
MASK_POLICY_REFERENCE = "reference"
MASK_POLICY_OBJECTS = "objects"
MASK_POLICIES = (MASK_POLICY_REFERENCE, MASK_POLICY_OBJECTS)

#: the non-learned fills of :mod:`tode.engine.fills` (``tode eval --fill``)
FILLS = ("raw", "nearest", "inpaint")

#: metadata keys of our weights (safetensors, :mod:`tode.models.checkpoint`) and of our ONNX
#: exports (:mod:`tode.deploy.onnx_format`): the network's config (JSON), the preprocessing
#: it was trained with (JSON) and the tode version that wrote the file
META_MODEL = "tode.model"
META_DATA = "tode.data"
META_VERSION = "tode.version"
