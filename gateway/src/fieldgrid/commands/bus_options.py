"""python-can's bus flags and the bus they describe; the gateway node's flags.

python-can's flags are on every subcommand, the node's on those that join the bus as a J1939
node (monitor, export, record).

``-i/--interface``, ``-c/--channel``, ``-b/--bitrate``, ``--fd``, ... come from
:func:`can.cli.add_bus_arguments`; what they leave open comes from python-can's
configuration (``~/.canrc``, ``CAN_INTERFACE`` / ``CAN_CHANNEL`` / ``CAN_CONFIG``). The bus is
opened by :func:`fieldgrid.protocol.bus.open_bus` (udp_multicast only in a lo-only namespace).

``--identity``, ``--address``, ``--fixed-address`` (:func:`add_node_arguments`) fall back on
the keys :data:`NODE_KEYS` of that same configuration (a ``[default]`` section line
``fieldgrid_identity = 17``, or ``CAN_CONFIG='{"fieldgrid_identity": 17}'``), then on
:class:`~fieldgrid.protocol.node.NodeOptions`' defaults (identity from
:func:`~fieldgrid.protocol.node.host_identity`). The keys never reach the bus.
"""

from __future__ import annotations

import argparse
from typing import TYPE_CHECKING, Any

import can
import can.cli
import can.util

from fieldgrid.errors import BusConfigError
from fieldgrid.protocol.bus import open_bus

if TYPE_CHECKING:
    from fieldgrid.protocol.node import NodeOptions

IDENTITY_KEY = "fieldgrid_identity"
ADDRESS_KEY = "fieldgrid_address"
ARBITRARY_KEY = "fieldgrid_arbitrary_address"
NODE_KEYS = (IDENTITY_KEY, ADDRESS_KEY, ARBITRARY_KEY)
"""python-can configuration keys of the gateway node (not bus arguments)."""
DEFAULT_ADDRESS_TEXT = "0xA0"
"""``fieldgrid.protocol.node.DEFAULT_ADDRESS`` for the help (a test keeps them equal): the
node module, which loads the DBC codec, is imported only when a command runs."""


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add python-can's bus flags (``-i -c -b --fd --data-bitrate --timing --bus-kwargs``)."""
    can.cli.add_bus_arguments(parser)


def _number(text: str) -> int:
    try:
        return int(text, 0)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number (e.g. 17, 0xA0)") from None


def add_node_arguments(parser: argparse.ArgumentParser) -> None:
    """Add ``--identity``, ``--address`` and ``--fixed-address`` (the node's NAME and address)."""
    group = parser.add_argument_group("gateway node (J1939 NAME and address)")
    group.add_argument(
        "--identity",
        type=_number,
        default=None,
        metavar="N",
        help=f"NAME identity number, 0..{(1 << 21) - 1}; unique per gateway on a bus (default: "
        f"python-can config key {IDENTITY_KEY}, else a hash of this host's machine id and "
        "the command)",
    )
    group.add_argument(
        "--address",
        type=_number,
        default=None,
        metavar="ADDR",
        help=f"preferred source address, 0..253 (default: config key {ADDRESS_KEY}, else "
        f"{DEFAULT_ADDRESS_TEXT}); when a lower NAME holds it the gateway moves to a free "
        "one of 128..247",
    )
    group.add_argument(
        "--fixed-address",
        action="store_true",
        default=None,
        help="not arbitrary-address capable: a lost address ends in 'cannot claim' instead of "
        f"a move (config key {ARBITRARY_KEY} = false)",
    )


def _merged_config(namespace: argparse.Namespace) -> dict[str, Any]:
    given: dict[str, Any] = {}
    for key in ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing"):
        if key in namespace and getattr(namespace, key) is not None:
            given[key] = getattr(namespace, key)
    if "bus_kwargs" in namespace:
        given.update(namespace.bus_kwargs)
    try:
        return dict(can.util.load_config(config=given))
    except can.CanInterfaceNotImplementedError as exc:
        raise BusConfigError(
            f"{exc}; pass -i/--interface (e.g. socketcan, udp_multicast, virtual) or set "
            "CAN_INTERFACE / ~/.canrc"
        ) from exc


def bus_config_from_namespace(namespace: argparse.Namespace) -> dict[str, Any]:
    """Merge the parsed bus flags with python-can's configuration (minus :data:`NODE_KEYS`).

    Raises:
        BusConfigError: no interface is given anywhere, or it is unknown to python-can.
    """
    return {k: v for k, v in _merged_config(namespace).items() if k not in NODE_KEYS}


def _config_int(config: dict[str, Any], key: str) -> int | None:
    value = config.get(key)
    if value is None or (isinstance(value, int) and not isinstance(value, bool)):
        return value
    try:
        return int(str(value), 0)
    except ValueError:
        raise BusConfigError(f"python-can config {key} = {value!r} is not a number") from None


def node_options_from_namespace(namespace: argparse.Namespace) -> NodeOptions:
    """The node options: flags, else python-can configuration keys, else the defaults.

    Raises:
        BusConfigError: a value out of range or not a number, or no usable bus config.
    """
    from fieldgrid.protocol.node import DEFAULT_ADDRESS, NodeOptions

    config = _merged_config(namespace)
    identity = getattr(namespace, "identity", None)
    if identity is None:
        identity = _config_int(config, IDENTITY_KEY)
    address = getattr(namespace, "address", None)
    if address is None:
        address = _config_int(config, ADDRESS_KEY)
    arbitrary = not namespace.fixed_address if getattr(namespace, "fixed_address", None) else None
    if arbitrary is None:
        value = config.get(ARBITRARY_KEY, True)
        if not isinstance(value, bool):
            raise BusConfigError(f"python-can config {ARBITRARY_KEY} = {value!r}: true or false")
        arbitrary = value
    try:
        return NodeOptions(
            identity=identity,
            preferred_address=DEFAULT_ADDRESS if address is None else address,
            arbitrary_address_capable=arbitrary,
        )
    except ValueError as exc:
        raise BusConfigError(f"gateway node: {exc}") from None


def open_bus_from_namespace(namespace: argparse.Namespace) -> can.BusABC:
    """Open the bus described by the parsed bus flags. Raises as :func:`open_bus`."""
    return open_bus(bus_config_from_namespace(namespace))
