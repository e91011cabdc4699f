"""Exception hierarchy of the fieldgrid gateway.

Every error that the package raises on purpose derives from :class:`FieldgridError`, so a
CLI or a test can catch one type. Argument errors (a value outside its field) are plain
:class:`ValueError`.
"""


class FieldgridError(Exception):
    """Base class of every fieldgrid gateway error."""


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
