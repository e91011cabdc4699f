"""python-can's bus flags, which every subcommand takes, and the bus they describe.

``-i/--interface``, ``-c/--channel``, ``-b/--bitrate``, ``--fd``, ... come from
:func:`can.cli.add_bus_arguments`; what they leave open comes from python-can's
configuration (``~/.canrc``, ``CAN_INTERFACE`` / ``CAN_CHANNEL``). The bus is opened by
:func:`fieldgrid.protocol.bus.open_bus` (udp_multicast only in a lo-only namespace).
"""

from __future__ import annotations

import argparse
from typing import Any

import can
import can.cli
import can.util

from fieldgrid.errors import BusConfigError
from fieldgrid.protocol.bus import open_bus


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """Add python-can's bus flags (``-i -c -b --fd --data-bitrate --timing --bus-kwargs``)."""
    can.cli.add_bus_arguments(parser)


def bus_config_from_namespace(namespace: argparse.Namespace) -> dict[str, Any]:
    """Merge the parsed bus flags with python-can's configuration.

    Raises:
        BusConfigError: no interface is given anywhere, or it is unknown to python-can.
    """
    given: dict[str, Any] = {}
    for key in ("interface", "channel", "bitrate", "fd", "data_bitrate", "timing"):
        if key in namespace and getattr(namespace, key) is not None:
            given[key] = getattr(namespace, key)
    if "bus_kwargs" in namespace:
        given.update(namespace.bus_kwargs)
    try:
        config = dict(can.util.load_config(config=given))
    except can.CanInterfaceNotImplementedError as exc:
        raise BusConfigError(
            f"{exc}; pass -i/--interface (e.g. socketcan, udp_multicast, virtual) or set "
            "CAN_INTERFACE / ~/.canrc"
        ) from exc
    return config



def open_bus_from_namespace(namespace: argparse.Namespace) -> can.BusABC:
    """Open the bus described by the parsed bus flags. Raises as :func:`open_bus`."""
    return open_bus(bus_config_from_namespace(namespace))
