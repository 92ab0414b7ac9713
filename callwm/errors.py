"""The one exception type for expected user errors.

The CLI turns a ``UserError`` into a one-line message on stderr and exit code 2, with no
traceback. Anything else is a bug and keeps its traceback.
"""


class UserError(Exception):
    """Bad input the user can fix: a wrong config key, a missing map, a corrupt file."""


class ConfigError(UserError):
    """A configuration key, value or file is invalid."""
