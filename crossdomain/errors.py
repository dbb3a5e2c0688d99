"""Public home of the toolkit's exceptions (``crossdomain.errors.CrossdomainError``)."""

from crossdomain.core.errors import CrossdomainError, FileFormatError, UnsupportedFormatError, ValidationError

__all__ = ["CrossdomainError", "FileFormatError", "UnsupportedFormatError", "ValidationError"]
