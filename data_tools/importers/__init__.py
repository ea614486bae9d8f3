"""Importers: real datasets on local disk converted to velnet's dataset-folder format (no downloads)."""

from .common import DatasetError  # noqa: F401
