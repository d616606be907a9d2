"""Exceptions raised by ogm2pgbm_jax.

Every error a user can cause (a bad file, a bad parameter) is an :class:`Ogm2PgbmError`
whose message is one line naming the file, field or value and what was expected.  The CLI
prints that line and exits 1; anything else is a bug and keeps its traceback.
"""

from __future__ import annotations


class Ogm2PgbmError(Exception):
    """Base class of the errors a user can fix."""


class MapError(Ogm2PgbmError, ValueError):
    """A map file (YAML or image) or an OccupancyGrid is malformed."""


class ParameterError(Ogm2PgbmError, ValueError):
    """A parameter is out of its allowed range."""
