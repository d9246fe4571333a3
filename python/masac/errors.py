"""The exception tree of masac.

Every error the package raises on purpose is a :class:`MasacError`. Each subclass also derives
from the built-in exception a Python user would expect (``ShapeError`` is a ``ValueError``,
``DTypeError`` a ``TypeError``), so ``except ValueError`` keeps working. The Rust core raises
these classes through one conversion helper in the bindings (``crates/masac_py/src/errors.rs``).
"""

from __future__ import annotations

__all__ = [
    "MasacError",
    "ShapeError",
    "DTypeError",
    "NonFiniteError",
    "NotARotationError",
    "SingularityError",
    "InvalidValueError",
    "ConfigError",
    "BufferError",
    "EmptyBufferError",
    "CorruptFileError",
    "MasacIOError",
    "SimulationError",
    "MissingDependencyError",
    "InternalError",
]


class MasacError(Exception):
    """Base class of every exception masac raises on purpose."""


class ShapeError(MasacError, ValueError):
    """An array argument has the wrong shape (the message names the argument)."""


class DTypeError(MasacError, TypeError):
    """An array argument has a dtype that cannot be read as real numbers."""


class NonFiniteError(MasacError, ValueError):
    """An input holds NaN or infinity; nothing was changed."""


class InvalidValueError(MasacError, ValueError):
    """A value out of its allowed range, or an unknown option."""


class NotARotationError(InvalidValueError):
    """A matrix that must be a rotation is not one within 1e-6 (an invalid value)."""


class SingularityError(MasacError, ValueError):
    """An orientation on a singular curve of the robot, where the Jacobian is undefined."""


class ConfigError(MasacError, ValueError):
    """A robot file or configuration with a missing, unknown or invalid key."""


class BufferError(MasacError, RuntimeError):  # noqa: A001 - the name is the domain's
    """A replay-buffer operation that cannot be carried out."""


class EmptyBufferError(BufferError, ValueError):
    """Sampling from a buffer that holds too few rows."""


class CorruptFileError(MasacError, ValueError):
    """A saved file that is truncated, corrupted or of a foreign format."""


class MasacIOError(MasacError, OSError):
    """A file could not be read or written."""


class SimulationError(MasacError, RuntimeError):
    """A numerical failure of the simulation."""


class MissingDependencyError(MasacError, ImportError):
    """A feature needs an optional package that is not installed (the message says how to
    install it)."""


class InternalError(MasacError, RuntimeError):
    """A bug in masac's Rust core, caught before it could crash the interpreter."""
