"""The exceptions the toolkit raises on purpose.

Every one of them derives from :class:`CrossdomainError`; the ones about bad input also derive
from :class:`ValueError`, so ``except ValueError`` keeps working for callers who do not know the
toolkit. The CLI catches these (and only these) and prints one line.
"""

from __future__ import annotations


class CrossdomainError(Exception):
    """Base of every error the toolkit raises on purpose."""


class ValidationError(CrossdomainError, ValueError):
    """An argument with the wrong shape, dtype, range or value."""


class FileFormatError(CrossdomainError, ValueError):
    """A file that cannot be what its name or header says (truncated, inconsistent, empty)."""


class UnsupportedFormatError(CrossdomainError, ValueError):
    """A file extension or model kind that the toolkit does not handle."""


class MissingDependencyError(CrossdomainError, ImportError):
    """An optional library (an install extra) that a requested feature needs is not installed."""
