"""User-facing errors: each is already one line naming the file, field or argument."""

from __future__ import annotations


class UserError(Exception):
    """Bad input or a missing optional piece; shown as one line, exit status 2."""


class MissingDependency(UserError):
    """An optional extra is needed for what was asked."""
