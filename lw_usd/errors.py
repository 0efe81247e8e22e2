"""One exception hierarchy for every error a user can cause.

Messages name the file as ``@file@``, the prim as ``<prim path>`` and the attribute as
``"attribute"``, and say what was expected and what was got. The CLI prints ``str(error)``
on one line and exits with status 2.
"""

from __future__ import annotations

__all__ = [
    "LangwidereError",
    "SurfaceError",
    "MuscleError",
    "FaceError",
    "AnimationError",
    "UsdError",
    "FileNotFound",
    "NotUsdFile",
    "CompositionError",
    "MissingPrim",
    "MissingAttribute",
    "WrongType",
    "WrongLength",
    "NonFiniteValue",
    "IndexOutOfRange",
    "UnknownToken",
    "InconsistentDimensions",
    "ValueOutOfRange",
    "OutputError",
    "UsageError",
    "LangwidereWarning",
]


class LangwidereError(Exception):
    """Base class of every error a user can cause; the CLI reports it in one line, exit 2."""


class SurfaceError(LangwidereError, ValueError):
    """Bad hierarchical-surface input (dimensions, indices, levels, parameters)."""


class MuscleError(LangwidereError, ValueError):
    """Bad muscle definition or activation, naming the muscle and the parameter."""


class FaceError(LangwidereError, ValueError):
    """Bad character data: unknown variant, AU, emotion, landmark."""


class AnimationError(LangwidereError, ValueError):
    """Bad animation script, timing file or capture, naming the file and the place."""


class UsdError(LangwidereError):
    """Base class of errors reading or writing USD; names @file@, <prim>, "attribute"."""


class FileNotFound(UsdError, FileNotFoundError):
    """An input file does not exist."""


class NotUsdFile(UsdError):
    """A file exists but USD cannot open it."""


class CompositionError(UsdError):
    """The stage opened with composition errors (unresolved sublayers, references, ...)."""


class MissingPrim(UsdError):
    """A required prim is absent."""


class MissingAttribute(UsdError):
    """A required attribute is absent or has no value."""


class WrongType(UsdError, TypeError):
    """An attribute has a different value type than the schema says."""


class WrongLength(UsdError):
    """An array attribute has the wrong number of elements."""


class NonFiniteValue(UsdError):
    """An attribute holds NaN or infinity."""


class IndexOutOfRange(UsdError):
    """An index attribute points outside its grid or array."""


class UnknownToken(UsdError):
    """A token attribute holds a value outside its allowed tokens."""


class InconsistentDimensions(UsdError):
    """Attributes that must agree with each other do not."""


class ValueOutOfRange(UsdError):
    """A numeric attribute is outside its documented range."""


class OutputError(LangwidereError):
    """An output cannot be written (would overwrite an input, folder missing, ...)."""


class UsageError(LangwidereError):
    """Bad command-line usage that argparse cannot catch (conflicting options, ...)."""


class LangwidereWarning(UserWarning):
    """Base class of the warnings langwidere issues (e.g. clamped muscle activations)."""
