"""The one error type that reaches the user as a single line."""


class HpsctlError(Exception):
    """A problem the user can fix: the message names it and says how."""
