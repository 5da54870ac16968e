"""The agent's exception root (under the project's ``models.errors.EpuckFleetError``)."""

from __future__ import annotations

from models.errors import EpuckFleetError


class AgentError(EpuckFleetError):
    """Root of the errors the agent raises."""


class PolicyRolloutError(AgentError):
    """The learned planner's rollout did not reach the goal (boxed in, looping, out of steps): A* takes over."""
