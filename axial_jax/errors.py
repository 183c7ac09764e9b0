"""The one exception type for bad user input.

Every check of a file, flag or configuration raises :class:`InputError` with a
one-line message naming the problem; the CLI turns it into exit status 2.
"""


class InputError(ValueError):
    """Bad input from the user: a file, a flag or a configuration value."""
