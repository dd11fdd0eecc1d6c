"""The exception tree of mpcbench.

Every class subclasses a built-in exception, so callers can catch either the
mpcbench class or the familiar built-in one. Messages name the offending field,
array, option or file and say what was expected.
"""

from __future__ import annotations


class MpcbenchError(Exception):
    """Base class of every error raised on purpose by mpcbench."""


class ParameterError(MpcbenchError, ValueError):
    """A physical or controller parameter is invalid (names the field)."""


class ProblemError(MpcbenchError, ValueError):
    """A QP is malformed (names the array, the expected and the found shape)."""


class SolverNotFound(MpcbenchError, LookupError):
    """No backend is registered under the requested name (lists the available ones)."""


class SolverNotInstalled(MpcbenchError, ImportError):
    """A backend is registered but its library is missing (names the extra to install)."""


class OptionError(MpcbenchError, TypeError):
    """An unknown option, or an option of the wrong type, was given to a backend."""


class StudyError(MpcbenchError, ValueError):
    """A study file is malformed (names the file, the key and what was expected)."""
