"""Errors of the scheduler. All derive from ``SchedulingError``, itself an ``EpuckFleetError``."""

from __future__ import annotations

from models.errors import EpuckFleetError


class SchedulingError(EpuckFleetError):
    """A scheduling instance, decision vector or algorithm setting is invalid."""


class UnreachableError(SchedulingError):
    """A task, drop zone or charger cannot be reached from some robot's start."""

    def __init__(self, what: str, where: tuple[float, float]) -> None:
        self.what = what
        self.where = where
        super().__init__(f"{what} at ({where[0]:.3f}, {where[1]:.3f}) m is unreachable on the grid")


class CalibrationError(SchedulingError):
    """The twin's measurements could not be fitted to the energy model."""
