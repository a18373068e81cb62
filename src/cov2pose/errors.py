"""Errors that say what to fix: the ``cov2pose`` command prints them as one line instead of a traceback.

``ValueError`` (a bad setting, file content or argument) and ``OSError`` (a missing, unreadable or existing
file) are such errors everywhere in cov2pose; :class:`UserError` marks the others.
"""

from __future__ import annotations


class UserError(Exception):
    """An error whose message tells the user what to change (weights that cannot be fetched, a failed run)."""
