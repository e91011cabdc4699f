"""Opening a bus: the udp_multicast safety and the echo filter.

:func:`open_bus` takes a python-can config dict (the subcommands build it from python-can's
bus flags and configuration) and:

* for ``udp_multicast``: refuses to open outside a network namespace that holds only ``lo``
  (the multicast must never leave the machine), defaults the channel to the IPv4 group
  :data:`DEFAULT_UDP_GROUP`, and wraps the bus in :class:`EchoFilterBus`, because
  udp_multicast delivers a bus's own transmissions back to it (SocketCAN does not);
* for every other interface: opens the bus unchanged.
"""

from __future__ import annotations

import collections
import socket
import threading
import time
from collections.abc import Callable
from typing import Any

import can

from fieldgrid.errors import BusConfigError, UnsafeNetworkError

UDP_MULTICAST = "udp_multicast"
DEFAULT_UDP_GROUP = "239.74.163.2"
"""IPv4 group of the ISOBUS channel (IPv6 does not work on a lo-only namespace)."""
DEFAULT_SENSOR_GROUP = "239.74.163.3"

NETNS_HINT = (
    "run it inside a private network namespace that holds only lo, e.g.\n"
    "  unshare -rn sh -c 'ip link set lo up && ip link set lo multicast on && "
    "ip route add 224.0.0.0/4 dev lo && exec fieldgrid ...'\n"
    "or use `fieldgrid demo`, which does this itself"
)


def interface_names() -> list[str]:
    """Network interfaces of the current network namespace (``socket.if_nameindex``)."""
    return [name for _index, name in socket.if_nameindex()]


def in_loopback_only_namespace() -> bool:
    """True when the current network namespace holds no interface but ``lo``."""
    return interface_names() == ["lo"]


def require_loopback_only_namespace(what: str = "udp_multicast") -> None:
    """Refuse to go on unless the network namespace holds only ``lo``.

    Raises:
        UnsafeNetworkError: another interface (eth0, ...) is present.
    """
    names = interface_names()
    if names != ["lo"]:
        raise UnsafeNetworkError(
            f"refusing to open {what}: this network namespace has interfaces "
            f"{', '.join(names)}, so its multicast could leave the machine; {NETNS_HINT}"
        )


def open_bus(config: dict[str, Any], *, check_namespace: bool = True) -> can.BusABC:
    """Open a bus from a python-can config dict (``interface``, ``channel``, ...).

    ``check_namespace=False`` skips the lo-only check; only for callers that made the
    namespace themselves.

    Raises:
        UnsafeNetworkError: udp_multicast outside a lo-only network namespace.
        BusConfigError: python-can could not open the bus.
    """
    config = dict(config)
    interface = config.get("interface")
    if interface == UDP_MULTICAST:
        if check_namespace:
            require_loopback_only_namespace()
        if not config.get("channel"):
            config["channel"] = DEFAULT_UDP_GROUP
    try:
        bus = can.Bus(**config)
    except (can.CanError, OSError, ValueError, TypeError) as exc:
        hint = SERIAL_HINT if interface in SERIAL_INTERFACES else ""
        raise BusConfigError(
            f"cannot open {interface} bus {config.get('channel')!r}: {exc}{hint}"
        ) from exc
    if interface == UDP_MULTICAST:
        return EchoFilterBus(bus)
    return bus


SERIAL_INTERFACES = ("slcan", "serial", "robotell", "seeedstudio")
"""python-can interfaces of USB-serial adapters (a tty through pyserial)."""
SERIAL_HINT = (
    "; check that the adapter is plugged in, that -c names its port (e.g. /dev/ttyACM0, "
    "/dev/ttyUSB0) and that this user may open it (group dialout)"
)


_EchoKey = tuple[int, bool, bytes]


class EchoFilterBus(can.BusABC):
    """Wrap a bus that receives its own transmissions, and drop those echoes.

    Every sent frame is remembered (arbitration id, extended flag, data) for
    ``expiry_s``; the first received copy of it is dropped, later copies (another node
    sending the same frame, e.g. a twin's address claim) pass. Which of two identical copies
    is the echo does not matter: they are the same frame. A send that raises is forgotten.
    ``expiry_s`` is generous (an echo on loopback comes within microseconds): an echo read
    after it would pass as a foreign frame, and our own claim taken for a twin's. At most
    ``capacity`` frames are remembered (the oldest are forgotten first), so memory is
    bounded. ``send`` and ``recv`` cost amortised O(1).

    Raises: whatever the wrapped bus raises.
    """

    def __init__(
        self,
        bus: can.BusABC,
        *,
        expiry_s: float = 2.0,
        capacity: int = 4096,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        """Wrap ``bus``; this wrapper owns it and shuts it down."""
        self.inner = bus
        self.channel_info = f"{bus.channel_info} (own echoes filtered)"
        self._expiry_s = expiry_s
        self._capacity = capacity
        self._clock = clock
        self._order: collections.deque[tuple[float, _EchoKey]] = collections.deque()
        self._pending: dict[_EchoKey, collections.deque[float]] = {}
        self._lock = threading.Lock()  # send and recv may run in different threads
        self.echoes_dropped = 0
        """Monotonic count of dropped echoes."""
        self.echoes_expired = 0
        """Monotonic count of sent frames whose echo never came (or came too late)."""
        self._can_protocol = bus.protocol
        super().__init__(channel=bus.channel_info)

    @staticmethod
    def _key(msg: can.Message) -> _EchoKey:
        return (msg.arbitration_id, bool(msg.is_extended_id), bytes(msg.data))

    def _expire(self, now: float) -> None:
        # _order holds every remembered send in time order; _pending[key] the send times of
        # that key whose echo is still awaited (a subset, also in time order). An entry
        # whose echo came is skipped when it leaves _order.
        while self._order and (
            now - self._order[0][0] > self._expiry_s or len(self._order) > self._capacity
        ):
            sent_at, key = self._order.popleft()
            times = self._pending.get(key)
            if times and times[0] <= sent_at:
                times.popleft()
                self.echoes_expired += 1
                if not times:
                    del self._pending[key]

    def send(self, msg: can.Message, timeout: float | None = None) -> None:
        """Send through the wrapped bus and remember the frame's echo."""
        key = self._key(msg)
        with self._lock:
            # remember first: the echo may arrive before inner.send returns
            now = self._clock()
            self._order.append((now, key))
            self._pending.setdefault(key, collections.deque()).append(now)
            self._expire(now)
        try:
            self.inner.send(msg, timeout)
        except BaseException:
            # No echo will come: a stale entry would swallow another node's identical frame
            # (a twin's address claim, which must be seen).
            with self._lock:
                times = self._pending.get(key)
                if times and times[-1] == now:
                    times.pop()
                    if not times:
                        del self._pending[key]
            raise

    def _recv_internal(self, timeout: float | None) -> tuple[can.Message | None, bool]:
        deadline = None if timeout is None else time.monotonic() + timeout
        while True:
            remaining = None if deadline is None else max(0.0, deadline - time.monotonic())
            msg = self.inner.recv(remaining)
            if msg is None:
                return None, False
            key = self._key(msg)
            with self._lock:
                self._expire(self._clock())
                times = self._pending.get(key)
                if not times:
                    return msg, False
                times.popleft()
                if not times:
                    del self._pending[key]
                self.echoes_dropped += 1
            # An echo is not a frame: read on (with what is left of the timeout, at least what
            # is already queued), or a caller polling with timeout 0 falls behind by one
            # frame per echo and its queue grows until the kernel drops frames.

    def fileno(self) -> int:
        """File descriptor of the wrapped bus (for asyncio notifiers)."""
        return self.inner.fileno()

    def shutdown(self) -> None:
        """Shut down the wrapped bus."""
        super().shutdown()
        self.inner.shutdown()
