"""A registry of depth-completion networks, so every model is built from one config.

Every registered network follows one contract: ``forward(rgb, depth)`` with rgb (N,3,H,W)
float in [0,1] and depth (N,1,H,W) float metres (0 = missing) returns (N,1,H,W) metres,
for any H, W >= :data:`tode.models.common.MIN_SIZE`.

Builders follow timm: ``builder(**kwargs)`` passes its options on to the network's class,
so every constructor argument is an option and none is restated; the class's signature
(the builder's return annotation) says which options exist.
"""

from __future__ import annotations

import importlib
import inspect
import typing
from collections.abc import Callable
from typing import Any

from torch import nn

from tode.data.preprocess import Preprocessing

ModelBuilder = Callable[..., nn.Module]

_REGISTRY: dict[str, ModelBuilder] = {}
#: the modules whose builders register the built-in networks (``@register_model``)
BUILTIN_MODULES = ("tode.models.tode_trans", "tode.models.dfnet", "tode.models.rgbd_fcn")


def _registered() -> dict[str, ModelBuilder]:
    """The registry, once every built-in network's module has been imported."""
    for module in BUILTIN_MODULES:
        importlib.import_module(module)
    return _REGISTRY


def register_model(name: str) -> Callable[[ModelBuilder], ModelBuilder]:
    """Decorator: register ``builder(**options) -> nn.Module`` under ``name``."""

    def decorator(builder: ModelBuilder) -> ModelBuilder:
        if name in _REGISTRY:
            raise ValueError(f"model {name!r} is already registered")
        _REGISTRY[name] = builder
        return builder

    return decorator


def list_models() -> list[str]:
    """Names of the registered models, sorted."""
    return sorted(_registered())


def model_options(name: str) -> inspect.Signature:
    """The options model ``name`` accepts: the signature of the class its builder returns
    when the builder passes ``**kwargs`` on (the timm way), else the builder's own."""
    registry = _registered()
    if name not in registry:
        raise ValueError(f"unknown model {name!r}; registered: {', '.join(list_models())}")
    builder = registry[name]
    signature = inspect.signature(builder)
    if any(p.kind is p.VAR_KEYWORD for p in signature.parameters.values()):
        returned = typing.get_type_hints(builder).get("return")
        if isinstance(returned, type):
            signature = inspect.signature(returned)
    return signature


def build_model(name: str, **options: Any) -> nn.Module:
    """Build the registered model ``name`` with ``options``.

    An option the model does not take raises ``ValueError`` naming it and the accepted
    ones. The returned module carries ``model_config`` = {"name": name, **options}, which
    is what our checkpoints store so that a file alone rebuilds its network, and
    ``preprocessing``, the package default :class:`~tode.data.preprocess.Preprocessing`
    until training (:class:`tode.engine.module.TodeModule`) or a checkpoint
    (:func:`tode.models.load_checkpoint`) sets the one it was trained with.
    """
    signature = model_options(name)
    try:
        signature.bind(**options)
    except TypeError as err:
        raise ValueError(f"bad options for model {name!r}: {err} (accepted: "
                         f"{', '.join(signature.parameters)})") from None
    try:
        model = _REGISTRY[name](**options)
    except TypeError as err:
        raise ValueError(f"bad options for model {name!r}: {err}") from err
    model.model_config = {"name": name, **options}
    model.preprocessing = Preprocessing()
    return model
