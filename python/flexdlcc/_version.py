"""The package's version, in a module of its own: every layer may read it (result.json and
the command line carry it) without importing the package's `__init__`."""
from __future__ import annotations

import importlib.metadata

__all__ = ["__version__"]


def _package_version() -> str:
    """The installed distribution's version (its metadata, so that it cannot drift from
    pyproject.toml); "0+unknown" when the package runs from a tree that was never installed."""
    try:
        return importlib.metadata.version("flexdlcc")
    except importlib.metadata.PackageNotFoundError:
        return "0+unknown"


__version__ = _package_version()
