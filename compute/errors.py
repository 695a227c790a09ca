"""Errors that reach users as one clear line (file, field, value), never as a traceback."""


class InputError(ValueError):
    """Bad user input: an unreadable scan, an option out of range, a missing file."""


class Cancelled(RuntimeError):
    """The job was cancelled by its caller (checked between and inside long stages)."""
