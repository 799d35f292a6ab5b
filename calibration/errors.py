"""The base class of every error a user can act on.

Anything raised as a :class:`ScannerError` (or a subclass) is a problem with
input, devices or configuration, not a bug: the command line prints its message
as one line and exits non-zero, without a traceback. Messages name the problem
and the way out.
"""


class ScannerError(Exception):
    """An error the user can fix; its message says what went wrong and what to do."""
