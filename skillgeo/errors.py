"""Errors that are the user's to fix, and where a failed run's traceback was logged.

`UserError` (a ``ValueError``): a bad config value, a bad argument, a run folder that cannot be
used.  The command line prints its message as one line and exits with its ``exit_code`` (2; 3 for
a folder that holds another run or is locked by a live run).  Any other exception is internal:
the command line exits 1 and logs the traceback (`log_folder` says where: a folder the failing
code attached to the exception with `note_log_folder`).  `Terminated` is SIGTERM as an exception
(a ``KeyboardInterrupt``, so that the same cleanup runs as for Ctrl-C).
"""

from __future__ import annotations

import signal
from pathlib import Path

__all__ = ["UserError", "Terminated", "terminate", "raise_if_terminated", "clear_terminated", "note_log_folder",
           "log_folder", "one_line"]

_ATTR = "skillgeo_log_folder"


class UserError(ValueError):
    """An error the user fixes (the message says what to change); ``exit_code`` for the command line."""

    exit_code = 2


class Terminated(KeyboardInterrupt):
    """The process received ``signum`` (SIGTERM), raised where it was running."""

    def __init__(self, signum: int = signal.SIGTERM):
        super().__init__(f"terminated by {signal.Signals(signum).name}")
        self.signum = int(signum)


# signals whose `Terminated` was raised; Python only prints an exception raised inside a gc callback
# or a __del__, so a run also checks this record between its stages (`raise_if_terminated`)
_PENDING: list[int] = []


def terminate(signum: int) -> None:
    """The SIGTERM handler's body: record the signal, then raise `Terminated` where the main thread runs."""
    _PENDING.append(int(signum))
    raise Terminated(signum)


def raise_if_terminated() -> None:
    """Raise `Terminated` again if a signal arrived whose exception was swallowed."""
    if _PENDING:
        raise Terminated(_PENDING[-1])


def clear_terminated() -> None:
    _PENDING.clear()


def note_log_folder(exc: BaseException, folder: Path) -> None:
    """Record on ``exc`` the folder its traceback belongs in (the innermost caller's wins)."""
    if getattr(exc, _ATTR, None) is None:
        try:
            setattr(exc, _ATTR, Path(folder))
        except AttributeError:  # pragma: no cover - exceptions without a __dict__
            pass


def log_folder(exc: BaseException) -> Path | None:
    """The folder `note_log_folder` recorded on ``exc``, or None."""
    return getattr(exc, _ATTR, None)


def one_line(msg: object) -> str:
    """``msg`` as one line: its lines joined by ``"; "``, blank ones dropped."""
    return "; ".join(s.strip() for s in str(msg).splitlines() if s.strip())
