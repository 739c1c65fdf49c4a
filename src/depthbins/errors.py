"""One exception type for bad input data; its message always names the file (and line or key)."""


class DataError(RuntimeError):
    """A data file is missing, unreadable or inconsistent. The message names the file."""
