"""The ground station's exception root (under the project's ``models.errors.EpuckFleetError``)."""

from __future__ import annotations

from models.errors import EpuckFleetError


class GroundError(EpuckFleetError):
    """Root of the errors the ground station raises."""
