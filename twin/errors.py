"""The twin's exception root (under the project's ``models.errors.EpuckFleetError``)."""

from __future__ import annotations

from models.errors import EpuckFleetError


class TwinError(EpuckFleetError):
    """Root of the errors the twin raises."""
