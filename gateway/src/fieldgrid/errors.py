"""Exception hierarchy of the fieldgrid gateway.

Every error that the package raises on purpose derives from :class:`FieldgridError`, so a
CLI or a test can catch one type. Argument errors (a value outside its field or range) are
:class:`InvalidValueError`, a :class:`ValueError` too. :func:`error_line` is the one place
that turns an exception a user can fix (these, a bus fault, a file system error) into the
CLI's one-line message; any other exception is a bug and keeps its traceback.
"""

from __future__ import annotations

import errno
import sys
from pathlib import Path


class FieldgridError(Exception):
    """Base class of every fieldgrid gateway error."""


class InvalidValueError(FieldgridError, ValueError):
    """A value outside its field or range: an argument, an option, a signal, a config key."""


class DbcNotFoundError(FieldgridError):
    """The fieldgrid DBC could not be located."""


class UnsafeNetworkError(FieldgridError):
    """A loopback-only bus (udp_multicast) was asked for outside a lo-only network namespace."""


class BusConfigError(FieldgridError):
    """The bus arguments or python-can configuration do not describe a usable bus."""


class UnknownMessageError(FieldgridError, KeyError):
    """A message name or PGN is not in the DBC."""


class MessageDecodeError(FieldgridError):
    """A frame of a known PGN could not be decoded (wrong length, bad multiplexer value)."""


class MessageEncodeError(FieldgridError):
    """Signals could not be encoded (missing signal, value out of range)."""


class DemoError(FieldgridError):
    """The demo could not be set up or the daemon failed."""


class LogReadError(FieldgridError):
    """A bus log cannot be read: missing, empty, not of its suffix's format, a bad line."""


class OutputPathError(FieldgridError):
    """An output file cannot be written where it was asked for (its folder is missing)."""


def check_output_path(path: str | Path) -> Path:
    """``path`` as a Path when a file can be created there; its folder is never created.

    Raises:
        OutputPathError: ``path`` is a folder, or its folder does not exist.
    """
    out = Path(path)
    if out.is_dir():
        raise OutputPathError(f"{out}: is a folder; name a file to write")
    folder = out.parent
    if not folder.is_dir():
        raise OutputPathError(
            f"{out}: folder {folder} does not exist; create it first or write elsewhere"
        )
    return out


_FILE_HINTS = {
    errno.ENOENT: "check the path",
    errno.EACCES: "check the file's permissions",
    errno.EPERM: "check the file's permissions",
    errno.ENOSPC: "free some space or write elsewhere",
    errno.EROFS: "write elsewhere",
    errno.EISDIR: "name a file, not a folder",
}


def error_line(exc: BaseException, bus: str = "the CAN bus") -> str | None:
    """The one-line message for an exception a user can do something about, else None.

    ``bus`` names the bus the command used (``bus socketcan can0``) for a bus fault. None
    means a bug: the caller lets the traceback through.
    """
    if isinstance(exc, UnknownMessageError) and exc.args:
        return str(exc.args[0])  # a KeyError's str() would quote it
    if isinstance(exc, FieldgridError):
        return str(exc)
    can = sys.modules.get("can")  # a bus fault needs python-can loaded; --help stays light
    if can is not None and isinstance(exc, can.CanError):
        return (
            f"{bus}: {exc}; check that the interface is up and connected "
            "(e.g. ip link set can0 up type can bitrate 250000) and that -i/-c name it"
        )
    if isinstance(exc, OSError):
        hint = _FILE_HINTS.get(exc.errno or 0)
        text = exc.strerror or str(exc)
        if exc.filename is not None:
            text = f"{exc.filename}: {text}"
        return f"{text}; {hint}" if hint else text
    return None
