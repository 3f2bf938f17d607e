"""Checkpoints: the authors' ``.tar``/``.pth``, our safetensors files, our Lightning ``.ckpt``.

Nothing here can run code from a file: torch pickles are read with
``torch.load(weights_only=True)``, and our own weights are safetensors.
"""

from __future__ import annotations

import json
import os
import pickle
import zipfile
from pathlib import Path
from typing import Any

import torch
from safetensors import SafetensorError
from safetensors.torch import load_file, save_file
from torch import nn

from tode.data.preprocess import AUTHORS_PREPROCESSING, Preprocessing
from tode.errors import InputError
from tode.fileio import atomic_path, read_safetensors_header
from tode.models.registry import build_model
from tode.names import META_DATA, META_MODEL, META_VERSION

#: keys of the authors' module that our network does not have: Swin's final norm and its
#: 1000-class head (unused by TODE-Trans), and the relative position index, which timm
#: keeps as a non-persistent buffer (recomputed identically from the window size)
OFFICIAL_UNUSED_PREFIXES = ("encoder.norm.", "encoder.head.")
OFFICIAL_BUFFER_SUFFIX = ".attn.relative_position_index"
#: the authors' network with their BatchNorm eps slip, which their weights were trained with
OFFICIAL_MODEL_CONFIG: dict[str, Any] = {"name": "tode", "bn_eps": "official"}

LIGHTNING_PREFIX = "model."
#: the hyperparameter that held the preprocessing in Lightning checkpoints written before
#: it was called ``preprocessing``
LEGACY_PREPROCESSING_HPARAM = "data_info"


def _torch_load(path: Path) -> Any:
    try:
        return torch.load(path, map_location="cpu", weights_only=True)
    except (pickle.UnpicklingError, zipfile.BadZipFile, EOFError, RuntimeError) as err:
        first = str(err).strip().splitlines()[0] if str(err).strip() else type(err).__name__
        raise InputError(f"{path}: not a readable weights-only torch checkpoint ({first})") from err


def official_state_dict(obj: Any, path: str | os.PathLike[str] = "<checkpoint>"
                        ) -> dict[str, torch.Tensor]:
    """The network weights from a loaded authors' checkpoint: a dict holding
    ``model_state_dict``, or a bare state dict; a ``module.`` prefix (DataParallel) is
    removed. Raises :class:`InputError` saying what was found otherwise."""
    if not isinstance(obj, dict):
        raise InputError(f"{path}: expected a dict of weights, found {type(obj).__name__}")
    state = obj.get("model_state_dict", obj)
    if not isinstance(state, dict) or not state:
        raise InputError(f"{path}: 'model_state_dict' is {type(state).__name__}, not a state dict")
    tensors = {k: v for k, v in state.items() if isinstance(v, torch.Tensor)}
    if not tensors:
        raise InputError(f"{path}: no tensors found; top-level keys are {sorted(obj)[:8]}")
    if all(k.startswith("module.") for k in tensors):
        tensors = {k[len("module."):]: v for k, v in tensors.items()}
    return tensors


def convert_official_state_dict(state: dict[str, torch.Tensor], model: nn.Module,
                                path: str | os.PathLike[str] = "<checkpoint>"
                                ) -> dict[str, torch.Tensor]:
    """Map the authors' key names onto ``model``'s (they are the same names by design),
    drop the keys listed in :data:`OFFICIAL_UNUSED_PREFIXES`, check the relative position
    index, and raise :class:`InputError` listing any other missing or unexpected key."""
    ours = model.state_dict()
    kept: dict[str, torch.Tensor] = {}
    for key, value in state.items():
        if key.startswith(OFFICIAL_UNUSED_PREFIXES):
            continue
        if key.endswith(OFFICIAL_BUFFER_SUFFIX):
            module = model.get_submodule(key[: -len(".relative_position_index")])
            if not torch.equal(module.relative_position_index.cpu(), value.long()):
                raise InputError(f"{path}: {key} differs from a 7x7-window Swin's index")
            continue
        kept[key] = value
    missing = sorted(set(ours) - set(kept))
    unexpected = sorted(set(kept) - set(ours))
    if missing or unexpected:
        raise InputError(f"{path}: not the authors' TODE-Trans weights: "
                         f"missing {_summarise(missing)}; unexpected {_summarise(unexpected)}")
    for key, value in kept.items():
        if value.shape != ours[key].shape:
            raise InputError(f"{path}: {key} has shape {tuple(value.shape)}, "
                             f"expected {tuple(ours[key].shape)}")
    return kept


def _summarise(keys: list[str], limit: int = 6) -> str:
    if not keys:
        return "none"
    more = f" (+{len(keys) - limit} more)" if len(keys) > limit else ""
    return ", ".join(keys[:limit]) + more


def load_official_checkpoint(path: str | os.PathLike[str], device: str | torch.device = "cpu"
                             ) -> nn.Module:
    """The authors' released TODE-Trans checkpoint (``.tar``/``.pth``) as our network, in
    eval mode, with their BatchNorm eps so its outputs match theirs."""
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    return _official_model(path, _torch_load(path)).to(device).eval()


def _official_model(path: Path, obj: Any) -> nn.Module:
    """Our network holding the authors' weights from the loaded ``obj``, with their
    preprocessing (320x240, [0, 10] m, bilinear colour)."""
    model = build_model(**OFFICIAL_MODEL_CONFIG)
    model.load_state_dict(convert_official_state_dict(official_state_dict(obj, path), model, path))
    model.checkpoint_info = {"format": "official", "path": str(path)}
    model.preprocessing = AUTHORS_PREPROCESSING
    return model


def save_checkpoint(model: nn.Module, path: str | os.PathLike[str],
                    preprocessing: Preprocessing | None = None) -> None:
    """Save ``model`` (built by ``build_model``) as safetensors, atomically, with its model
    config and its preprocessing (``preprocessing``, default ``model.preprocessing``: what
    it was trained with) in the metadata (:meth:`Preprocessing.to_dict`)."""
    from tode import __version__

    config = getattr(model, "model_config", None)
    if not config:
        raise ValueError("model has no model_config; build it with tode.models.build_model")
    preprocessing = preprocessing or getattr(model, "preprocessing", None)
    if not isinstance(preprocessing, Preprocessing):
        raise ValueError("model has no preprocessing; build it with tode.models.build_model "
                         "or pass preprocessing=")
    metadata = {META_MODEL: json.dumps(config),
                META_DATA: json.dumps(preprocessing.to_dict()), META_VERSION: __version__}
    tensors = {k: v.detach().cpu().contiguous() for k, v in model.state_dict().items()}
    with atomic_path(path) as tmp:
        save_file(tensors, str(tmp), metadata=metadata)


def _load_safetensors(path: Path) -> nn.Module:
    header = read_safetensors_header(path)
    try:
        state = load_file(str(path))
    except (SafetensorError, OSError, ValueError) as err:
        raise InputError(f"{path}: not a readable safetensors file ({err})") from err
    if header is None:
        raise InputError(f"{path}: safetensors file without tode model metadata "
                         f"('{META_MODEL}'); was it written by tode?")
    config, preprocessing = header
    model = build_model(**config)
    _load_strict(model, state, path)
    model.checkpoint_info = {"format": "safetensors", "path": str(path)}
    model.preprocessing = preprocessing
    return model


def _load_strict(model: nn.Module, state: dict[str, torch.Tensor], path: Path) -> None:
    result = model.load_state_dict(state, strict=False)
    if result.missing_keys or result.unexpected_keys:
        raise InputError(f"{path}: weights do not fit {model.model_config}: missing "
                         f"{_summarise(result.missing_keys)}; unexpected "
                         f"{_summarise(result.unexpected_keys)}")


def _load_lightning(path: Path, obj: dict[str, Any]) -> nn.Module:
    hparams = obj.get("hyper_parameters") or {}
    config = hparams.get("model")
    if not isinstance(config, dict) or "name" not in config:
        raise InputError(f"{path}: Lightning checkpoint without a tode model config in "
                         "hyper_parameters['model']")
    state = {k[len(LIGHTNING_PREFIX):]: v for k, v in obj["state_dict"].items()
             if k.startswith(LIGHTNING_PREFIX)}
    model = build_model(**config)
    _load_strict(model, state, path)
    model.checkpoint_info = {"format": "lightning", "path": str(path)}
    recorded = hparams.get("preprocessing", hparams.get(LEGACY_PREPROCESSING_HPARAM))
    model.preprocessing = Preprocessing.from_dict(recorded, path)
    return model


def load_checkpoint(path: str | os.PathLike[str], device: str | torch.device = "cpu"
                    ) -> nn.Module:
    """Any checkpoint tode reads, as a network in eval mode on ``device``.

    Formats: our ``.safetensors`` (config in its metadata), our Lightning ``.ckpt``
    (``hyper_parameters['model']``), and the authors' ``.tar``/``.pth``. The returned
    module has ``model_config``, ``checkpoint_info`` = {"format", "path"} and
    ``preprocessing``, the :class:`~tode.data.preprocess.Preprocessing` it was trained
    with: the file's record through :meth:`Preprocessing.from_dict` (the one fallback
    rule: what a file does not record takes the package default), the authors'
    (:data:`~tode.data.preprocess.AUTHORS_PREPROCESSING`) for their ``.tar``/``.pth``.
    A record that breaks the contract raises InputError naming the file.
    """
    path = Path(path)
    if not path.is_file():
        raise InputError(f"{path}: checkpoint not found")
    if path.suffix == ".safetensors":
        model = _load_safetensors(path)
    else:
        obj = _torch_load(path)
        if isinstance(obj, dict) and "state_dict" in obj and "hyper_parameters" in obj:
            model = _load_lightning(path, obj)
        else:
            model = _official_model(path, obj)
    return model.to(device).eval()
