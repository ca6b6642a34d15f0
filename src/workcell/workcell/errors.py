"""Project exceptions raised at the boundaries (bad input from outside the process).

Each names the thing and the cause, so a node can log it, count it on /diagnostics
and keep running, and a command can print it and exit non-zero without a traceback.
"""

from __future__ import annotations


class WorkcellError(Exception):
    """Base of every error the workcell raises on purpose."""


class InputError(WorkcellError):
    """A message or file from outside is unusable (encoding, size, NaN depth, ...)."""


class CameraInfoError(InputError):
    """Camera intrinsics are missing or invalid."""


class BagError(WorkcellError):
    """A bag directory is missing, not a bag, truncated, or lacks a topic."""


class CheckpointError(WorkcellError):
    """A checkpoint is missing, corrupt, or was trained with another config."""


class ConfigError(WorkcellError):
    """A configuration value or preset name is invalid."""


class SimError(WorkcellError):
    """The simulator could not do what was asked (bad object name, no free pose, ...)."""


class DatasetError(WorkcellError):
    """A dataset directory is missing, incomplete, or of another kind."""


class ResourceError(WorkcellError):
    """An installed file (a package's share directory, a shipped model, a launch file) cannot be found."""
