"""The project's exception root, ``models``' own root and its subclasses.

Each package has its root under ``EpuckFleetError``: ``ModelsError`` here, ``TwinError``
(``twin.errors``), ``AgentError`` (``agent.errors``), ``GroundError`` (``ground.errors``).
Libraries raise these; only entry points print them and exit non-zero (catching
``EpuckFleetError``). Every subclass carries the offending value and where it came from,
so a user can act on the message.
"""

from __future__ import annotations


class EpuckFleetError(Exception):
    """Root of every error this project raises on purpose."""


class ModelsError(EpuckFleetError):
    """Root of the errors ``models`` raises."""


class ArchitectureError(ModelsError):
    """A network architecture (from a model card or a config) names a class or shape that does not exist."""


class ScenarioError(ModelsError):
    """A scenario file (or generated scenario) is invalid.

    ``source`` is the file path or generator spec, ``field`` a dotted path into the
    document such as ``robots[1].start.x_m``, ``reason`` says what is wrong.
    """

    def __init__(self, source: str, field: str, reason: str) -> None:
        self.source = source
        self.field = field
        self.reason = reason
        where = f"{source}: {field}" if field else source
        super().__init__(f"{where}: {reason}")


class NoPathError(ModelsError):
    """No collision-free path joins two points on the grid."""

    def __init__(self, start: tuple[float, float], goal: tuple[float, float]) -> None:
        self.start = start
        self.goal = goal
        super().__init__(f"no collision-free path from {start} to {goal}")


class BridgeError(ModelsError):
    """The twin <-> agent bridge was misused or got a malformed message."""


class ConfigError(ModelsError):
    """A run-time setting is invalid (rates, ports, durations...)."""
