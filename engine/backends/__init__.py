"""Backends behind one interface; see ``base``. Nothing heavy is imported here."""

from .base import BACKENDS, Backend, BackendConfig, BackendError, create_backend

__all__ = ["BACKENDS", "Backend", "BackendConfig", "BackendError", "create_backend"]
