"""Errors of the scheduler. All derive from ``SchedulingError``, under the ground's root ``GroundError``."""

from __future__ import annotations

from ground.errors import GroundError


class SchedulingError(GroundError):
    """A scheduling instance, decision vector or algorithm setting is invalid."""


class UnreachableError(SchedulingError):
    """A task, drop zone or charger cannot be reached from some robot's start."""

    def __init__(self, what: str, where: tuple[float, float]) -> None:
        self.what = what
        self.where = where
        super().__init__(f"{what} at ({where[0]:.3f}, {where[1]:.3f}) m is unreachable on the grid")


class CalibrationError(SchedulingError):
    """The twin's measurements could not be fitted to the energy model."""
