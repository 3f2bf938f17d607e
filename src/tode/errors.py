"""Error types shared by the library and the command line, and the one-line form of an
error's message that the command line prints."""


class InputError(ValueError):
    """Bad user input: a wrong size, dtype, a corrupt or missing file.

    The command line prints its message as one line and exits with code 2.
    Messages should name the file (when there is one) and the problem.
    """


def first_line(err: BaseException) -> str:
    """The first non-blank line of ``err``'s message (stripped), or its type's name when
    the message is empty: what a one-line report of a library's error shows."""
    lines = [line.strip() for line in str(err).splitlines() if line.strip()]
    return lines[0] if lines else type(err).__name__
