"""Errors raised for bad user input: the CLIs print them as one ``error:`` line."""


class PFError(Exception):
    """A user-facing error: bad input, corrupt file, unsupported version.

    Command-line entry points catch it, print ``error: <message>`` on one line and exit 2.
    """


def one_line(exc: BaseException) -> str:
    """The exception's message folded onto one line."""
    text = " ".join(str(exc).split())
    return text or exc.__class__.__name__
