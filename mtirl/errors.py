"""Typed exceptions. The CLI turns every `MtirlError` into a one-line message and exit code 2."""

from __future__ import annotations


class MtirlError(Exception):
    """Base class of the errors a user can cause and fix (bad names, bad values, bad files)."""


class UnknownNameError(MtirlError, KeyError):
    """A name that is not registered in an entry-point group."""

    def __str__(self) -> str:  # KeyError would quote the message
        return str(self.args[0])


class PluginLoadError(MtirlError):
    """A registered plugin that raised while importing, or does not satisfy its contract."""


class DuplicateNameError(MtirlError):
    """Two distributions register the same name in one entry-point group."""


class ConfigError(MtirlError, ValueError):
    """An unknown, ill-typed or out-of-range configuration value."""


class UnsupportedError(ConfigError):
    """An algorithm that cannot run on this suite (a per-task or latent-code method on a suite
    whose tasks are described by descriptors); a matrix marks such cells unsupported."""


class BatchShapeError(MtirlError, ValueError):
    """A batch whose arrays disagree in shape or dtype."""


class RunDirError(MtirlError):
    """An output folder that already holds a different run."""
