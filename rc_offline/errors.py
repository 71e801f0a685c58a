"""User-facing errors: one line that says which file, what is wrong, and what to do."""

from __future__ import annotations

import contextlib
import errno
import os
import re
from collections.abc import Iterator
from pathlib import Path


class RcOfflineError(Exception):
    """An error caused by user input. The CLI prints ``str(err)`` alone and exits 2."""


def suggest(name: str, choices: list[str]) -> str:
    """A 'did you mean' hint for an unknown name, or the list of known names."""
    import difflib

    close = difflib.get_close_matches(name, choices, n=3, cutoff=0.5)
    if close:
        return f"did you mean {', '.join(repr(c) for c in close)}?"
    return f"known: {', '.join(sorted(choices))}"


# -- files that cannot be written -------------------------------------------------------------
# What the user can do about each OS error a write meets; an errno not named here is a bug or
# an unusual system, and keeps its traceback.
WRITE_FIXES: dict[int, str] = {
    errno.ENOSPC: "free space on that file system",
    errno.EDQUOT: "free space or ask for a larger disk quota",
    errno.EFBIG: "the file system (or `ulimit -f`) refuses a file that large; raise the limit "
                 "or write elsewhere",
    errno.EACCES: "make it writable for this user or write elsewhere",
    errno.EPERM: "make it writable for this user or write elsewhere",
    errno.EROFS: "that file system is mounted read-only; write elsewhere",
    errno.EIO: "the disk reported an I/O error; check it (dmesg) or write elsewhere",
    errno.ENOTDIR: "a folder in that path is a regular file; choose another path",
}
# safetensors' Rust errors carry the errno in their text only:
# "Error while serializing: I/O error: No space left on device (os error 28)"
_RUST_ERRNO = re.compile(r"\(os error (\d+)\)|Os \{ code: (\d+)")


def write_errno(err: BaseException) -> int | None:
    """The errno of a failed write if it is one :data:`WRITE_FIXES` knows, else None."""
    code = err.errno if isinstance(err, OSError) else None
    if code is None and type(err).__name__ == "SafetensorError":
        match = _RUST_ERRNO.search(str(err))
        code = int(match.group(1) or match.group(2)) if match else None
    return code if code in WRITE_FIXES else None


def fix_for(code: int) -> str:
    """What to do about write error ``code`` (one of :data:`WRITE_FIXES`)."""
    return WRITE_FIXES[code]


def os_error_line(err: BaseException) -> str | None:
    """The CLI's last resort for an OS error no write path translated (a library's write
    rc-offline does not wrap, e.g. a Hub download): one line from the exception itself, with
    its file when it names one; None if it is not an error :data:`WRITE_FIXES` knows."""
    code = write_errno(err)
    if code is None:
        return None
    where = getattr(err, "filename", None)
    return (f"{where or 'a file'}: {os.strerror(code)} ({errno.errorcode.get(code, code)}); "
            f"{WRITE_FIXES[code]}, then run the command again")


class WriteError(RcOfflineError):
    """A file rc-offline writes could not be written: disk full, quota, read-only, no
    permission, I/O error. ``then`` is what to run once that is fixed; a caller that knows
    better (``transfer``: resume the run) replaces it with :meth:`instead`."""

    def __init__(self, path: str | Path, code: int, then: str):
        self.path, self.code, self.then = Path(path), code, then
        super().__init__(str(self))

    def __str__(self) -> str:
        return (f"{self.path}: cannot write ({os.strerror(self.code)}, "
                f"{errno.errorcode.get(self.code, self.code)}); {WRITE_FIXES[self.code]}, "
                f"then {self.then}")

    def instead(self, then: str, path: str | Path | None = None) -> WriteError:
        return WriteError(self.path if path is None else path, self.code, then)


AGAIN = "run the command again (nothing was written)"


def as_write_error(err: BaseException, path: str | Path, then: str = AGAIN
                   ) -> WriteError | None:
    """``err`` as a :class:`WriteError` naming ``path``, or None if it is not a write error."""
    if isinstance(err, WriteError):
        return err
    code = write_errno(err)
    return None if code is None else WriteError(path, code, then)


@contextlib.contextmanager
def writing(path: str | Path, then: str = AGAIN, *, override: bool = False) -> Iterator[None]:
    """Turn an OS error of a write inside the block into the one-line :class:`WriteError`
    naming ``path`` (the output the user chose, not a hidden temp file). The caller's own
    cleanup (``except BaseException: remove the temp dir; raise``) still runs inside. A
    :class:`WriteError` from deeper keeps its path and, unless ``override``, its ``then``."""
    try:
        yield
    except Exception as err:
        translated = as_write_error(err, path, then)
        if translated is None or (translated is err and not override):
            raise
        release_frames(err)
        raise (translated.instead(then) if translated is err else translated) from None


def release_frames(err: BaseException) -> None:
    """Drop the locals of the failed write's frames: they can hold its open files (pyarrow's
    ParquetWriter, whose close failed too), which would keep the space of the removed temp
    files taken in a long-lived process (a Ray worker) until the next garbage collection."""
    import traceback

    for exc in (err, err.__context__, err.__cause__):
        if exc is not None and exc.__traceback__ is not None:
            traceback.clear_frames(exc.__traceback__)
