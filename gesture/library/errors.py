"""The gesture library's error type.

`LibraryError` is a `UserError`: a library directory, metadata line, clip or SeG file that
cannot be used. Its message names the file (and line or row) and what to do about it.
"""

from __future__ import annotations

from control.errors import UserError


class LibraryError(UserError):
    """A library directory, metadata line, clip or SeG file that cannot be used."""
