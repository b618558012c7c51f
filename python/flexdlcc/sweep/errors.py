"""The errors of a sweep, and how to install what it optionally needs."""
from __future__ import annotations

__all__ = ["SweepError", "SweepDefinitionError", "INSTALL_HINT"]


INSTALL_HINT = "pip install flexdlcc[sweep]"


class SweepError(ValueError):
    """A sweep that cannot run: a bad grid (the message names the axis or option and the
    allowed form)."""


class SweepDefinitionError(SweepError):
    """The output folder holds another sweep (its sweep.json differs from this definition)."""
