"""Exceptions of the robot model."""

__all__ = ['ModelConfigError', 'UnreachableError']


class ModelConfigError(ValueError):
    """The URDF or config/robot.yaml is missing, malformed or out of range."""


class UnreachableError(ValueError):
    """A task-space point the arm cannot reach (distance or joint limits)."""
