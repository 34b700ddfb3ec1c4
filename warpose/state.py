"""Older imports: ``resolve_device`` (now in :mod:`warpose.device`) and ``cloud_sigma`` (now in
:mod:`warpose.geometry64`). The search's device state lives in :mod:`warpose.search.state`."""

from __future__ import annotations

from .device import resolve_device  # noqa: F401
from .geometry64 import cloud_sigma  # noqa: F401

__all__ = ["resolve_device", "cloud_sigma"]
