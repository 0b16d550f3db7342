"""The rink_sim exception family.

Every error a user can cause is one of these, raised (never asserted), with a message that names the
file, the field or frame, the value received and what is allowed. The CLI prints ``str(error)``
as one line and exits with status 2.
"""

from __future__ import annotations


class RinkSimError(Exception):
    """Base class of every error rink_sim raises on purpose."""


class SceneError(RinkSimError):
    """A scene file or scene name is invalid (malformed, missing field, bad value, unknown name)."""


class ConfigError(RinkSimError):
    """A parameter or command-line option has a value that is not allowed."""


class OutputError(RinkSimError):
    """An output cannot be written (missing or unwritable folder, full disk, ...)."""


class DataError(RinkSimError):
    """Provider data (e.g. Big Data Cup CSV) cannot be imported."""


class SimulationError(RinkSimError):
    """The simulation reached a state it must never reach (NaN, body off the ice, ...)."""
