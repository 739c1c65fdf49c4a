"""The data layer's name for :class:`depthbins.errors.DataError` (defined on the bottom floor, beside
the file helpers that raise it)."""

from depthbins.errors import DataError

__all__ = ["DataError"]
