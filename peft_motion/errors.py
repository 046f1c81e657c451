"""The package's own exception types: a user's input (a config, a data file, a checkpoint, an output folder) that
cannot be used. Their message names the file (and field, line or column) and what was expected; the CLI prints it
as one line, ``peft-motion <command>: error: <message>`` (a traceback only with ``--debug`` or
``PEFT_MOTION_DEBUG=1``).

Each type also derives from the built-in one a caller would catch (``ValueError``, ``FileNotFoundError``, …).
"""

from __future__ import annotations


__all__ = ["ConfigError", "DataError", "DataFileNotFoundError", "OutputDirError", "PeftMotionError", "UnsafeFileError"]


class PeftMotionError(Exception):
    """Base of the errors that come from what the user gave, not from a bug."""


class ConfigError(PeftMotionError, ValueError):
    """A config file (or what it names) cannot be used; the message names the file, the field and the fix."""


class DataError(PeftMotionError, ValueError):
    """A data file (annotations, mask, image, zarr, cache, split) is malformed or inconsistent."""


class DataFileNotFoundError(PeftMotionError, FileNotFoundError):
    """A data file or folder the input names is not there."""


class UnsafeFileError(PeftMotionError, ValueError):
    """A file is refused unread (e.g. a pickle that could run code)."""


class OutputDirError(PeftMotionError, OSError):
    """An output folder cannot be made or used (a file in the way, a lock held by another run)."""
