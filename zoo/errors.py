"""Errors that name what is wrong and where."""
from __future__ import annotations

__all__ = ["ConfigError", "DataError", "CheckpointError", "CheckpointNotFound", "check"]


class ConfigError(ValueError):
    """A configuration value is missing or out of range; ``key`` is its dotted config path."""

    def __init__(self, key: str, message: str):
        self.key = key
        super().__init__(f"{key}: {message}")


class DataError(ValueError):
    """An input file or array is malformed; the message names the file (and line) and what was expected."""


class CheckpointError(DataError):
    """A file given as a checkpoint cannot be used: the message names the file and the reason."""


class CheckpointNotFound(CheckpointError, FileNotFoundError):
    """A checkpoint path that does not exist."""


def check(condition: bool, key: str, message: str) -> None:
    """Raise :class:`ConfigError` for ``key`` unless ``condition`` holds."""
    if not condition:
        raise ConfigError(key, message)
