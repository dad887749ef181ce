"""The project's error for bad input. Every malformed file, setting or option raises a subclass of
:class:`InputError` whose message names the file, table and key (or the option) and the bad value;
the command line prints it as one line and exits with status 2."""


class InputError(ValueError):
    """Bad input; the message says where and what."""
