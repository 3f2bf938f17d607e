"""What a completion keeps from the raw depth (the policy). No torch import.

- ``replace``: the network's output everywhere (what the paper evaluates; the default);
- ``fill-mask``: the network inside ``mask`` (e.g. the transparent objects), the raw depth
  exactly, holes included, outside it;
- ``fill-missing``: the raw depth where it is valid (inside the depth range), the network
  where it is missing.
"""

from __future__ import annotations

from typing import Literal, get_args

import numpy as np

from tode.errors import InputError

Policy = Literal["replace", "fill-mask", "fill-missing"]
POLICIES: tuple[Policy, ...] = get_args(Policy)
DEFAULT_POLICY: Policy = "replace"


def check_policy(policy: str, has_mask: bool = True) -> Policy:
    """``policy`` if it is one of :data:`POLICIES` (and, for "fill-mask", ``has_mask``),
    else InputError."""
    if policy not in POLICIES:
        raise InputError(f"policy must be one of {', '.join(POLICIES)}, got {policy!r}")
    if policy == "fill-mask" and not has_mask:
        raise InputError("policy 'fill-mask' needs a mask")
    return policy  # type: ignore[return-value]


def apply_policy(policy: Policy, network: np.ndarray, raw: np.ndarray,
                 mask: np.ndarray | None, raw_valid: np.ndarray) -> np.ndarray:
    """(H,W) metres: the network's ``network`` (H,W) metres combined with the ``raw``
    (H,W) metres by ``policy``; ``mask`` (H,W) bool is needed by "fill-mask",
    ``raw_valid`` (H,W) bool marks the raw depths "fill-missing" keeps (checked
    beforehand by :func:`check_policy`)."""
    if policy == "fill-mask":
        return np.where(mask, network, raw)
    if policy == "fill-missing":
        return np.where(raw_valid, raw, network)
    return network
