"""The exceptions the toolkit raises on purpose.

Every one of them derives from :class:`CrossdomainError`; the ones about bad input also derive
from :class:`ValueError`, so ``except ValueError`` keeps working for callers who do not know the
toolkit. The CLI catches these (and only these) and prints one line.
"""

from __future__ import annotations


class CrossdomainError(Exception):
    """Base of every error the toolkit raises on purpose.

    Examples
    --------
    >>> issubclass(ValidationError, CrossdomainError), issubclass(MissingDependencyError, CrossdomainError)
    (True, True)
    """


class ValidationError(CrossdomainError, ValueError):
    """An argument with the wrong shape, dtype, range or value.

    Examples
    --------
    >>> try:
    ...     raise ValidationError("radius_px: expected >= 0, got -1")
    ... except ValueError as exc:
    ...     print(type(exc).__name__, exc)
    ValidationError radius_px: expected >= 0, got -1
    """


class FileFormatError(CrossdomainError, ValueError):
    """A file that cannot be what its name or header says (truncated, inconsistent, empty).

    Examples
    --------
    >>> isinstance(FileFormatError("scan.las: header says 10 points, the file holds 7"), ValueError)
    True
    """


class UnsupportedFormatError(CrossdomainError, ValueError):
    """A file extension or model kind that the toolkit does not handle.

    Examples
    --------
    >>> str(UnsupportedFormatError("scan.xyz: unsupported point-cloud extension '.xyz'"))[:9]
    'scan.xyz:'
    >>> issubclass(UnsupportedFormatError, ValueError)
    True
    """


class MissingDependencyError(CrossdomainError, ImportError):
    """An optional library (an install extra) that a requested feature needs is not installed.

    Examples
    --------
    >>> try:
    ...     raise MissingDependencyError("open3d is not installed: pip install 'crossdomain[open3d]'")
    ... except ImportError as exc:
    ...     print(str(exc).split(":")[0])
    open3d is not installed
    """
