"""A registry of depth-completion networks, so every model is built from one config.

Every registered network follows one contract: ``forward(rgb, depth)`` with rgb (N,3,H,W)
float in [0,1] and depth (N,1,H,W) float metres (0 = missing) returns (N,1,H,W) metres,
for any H, W >= :data:`tode.models.common.MIN_SIZE`.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

from torch import nn

ModelBuilder = Callable[..., nn.Module]

_REGISTRY: dict[str, ModelBuilder] = {}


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
    return sorted(_REGISTRY)


def build_model(name: str, **options: Any) -> nn.Module:
    """Build the registered model ``name`` with ``options``.

    The returned module carries ``model_config`` = {"name": name, **options}, which is what
    our checkpoints store so that a file alone rebuilds its network.
    """
    if name not in _REGISTRY:
        raise ValueError(f"unknown model {name!r}; registered: {', '.join(list_models())}")
    try:
        model = _REGISTRY[name](**options)
    except TypeError as err:
        raise ValueError(f"bad options for model {name!r}: {err}") from err
    model.model_config = {"name": name, **options}
    return model
