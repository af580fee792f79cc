"""The one exception type a user can cause; the CLI turns it into a red line and exit code 2."""


class DexemgError(Exception):
    """A problem the user can fix (bad file, bad config, missing device).

    The message says what happened and, where possible, what to do about it.
    """

    def __init__(self, message: str) -> None:
        super().__init__(message)
        self.message = message

    def __str__(self) -> str:
        return self.message


_PHRASES = {
    "EndOfFile": "the file ends in the middle of a record",  # mcap's, raised with no text
    "EOFError": "the file ends early",
}


def describe(exc: BaseException) -> str:
    """An exception as a phrase for a message: never an empty `(Name: )`."""
    text = str(exc).strip()
    kind = type(exc).__name__
    if kind in _PHRASES:
        return _PHRASES[kind] + (f" ({text})" if text else "")
    return f"{kind}: {text}" if text else kind
