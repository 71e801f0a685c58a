"""User-facing errors: one line that says which file, what is wrong, and what to do."""

from __future__ import annotations


class RcOfflineError(Exception):
    """An error caused by user input. The CLI prints ``str(err)`` alone and exits 2."""


def suggest(name: str, choices: list[str]) -> str:
    """A 'did you mean' hint for an unknown name, or the list of known names."""
    import difflib

    close = difflib.get_close_matches(name, choices, n=3, cutoff=0.5)
    if close:
        return f"did you mean {', '.join(repr(c) for c in close)}?"
    return f"known: {', '.join(sorted(choices))}"
