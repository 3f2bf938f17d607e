"""Error types shared by the library and the command line."""


class InputError(ValueError):
    """Bad user input: a wrong size, dtype, a corrupt or missing file.

    The command line prints its message as one line and exits with code 2.
    Messages should name the file (when there is one) and the problem.
    """
