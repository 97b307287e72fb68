"""Errors of the io layer that light modules (``stokesfil.api``) subclass without h5py."""

from __future__ import annotations

__all__ = ["NotResumable"]


class NotResumable(ValueError):
    """The file cannot be continued (finished, failed, or without a usable checkpoint)."""
