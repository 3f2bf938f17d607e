"""Networks: TODE-Trans, the baselines, and checkpoint import/export.

Importing this package registers every network (each module decorates its builder with
:func:`register_model`).
"""

from tode.models import dfnet, rgbd_fcn, tode_trans  # noqa: F401  (registers the models)
from tode.models.checkpoint import load_checkpoint, load_official_checkpoint, save_checkpoint
from tode.models.registry import build_model, list_models, model_options, register_model

__all__ = ["build_model", "list_models", "load_checkpoint", "load_official_checkpoint",
           "model_options", "register_model", "save_checkpoint"]
