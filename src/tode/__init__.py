"""tode: depth completion for transparent objects in RGB-D images (TODE-Trans)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

__version__ = "0.1.0"

if TYPE_CHECKING:
    from tode.deploy import DepthCompleter

from tode.pretrained import list_pretrained

__all__ = ["DepthCompleter", "__version__", "list_pretrained"]


def __getattr__(name: str) -> Any:
    # Lazy so that `import tode` (and `tode --help`) does not pull in torch.
    if name == "DepthCompleter":
        from tode.deploy import DepthCompleter

        return DepthCompleter
    raise AttributeError(f"module 'tode' has no attribute {name!r}")
