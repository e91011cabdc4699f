"""Fixtures of the ISOBUS tier: the AgIsoStack++ test peers (hil_tests/isobus_peer).

- ``isobus_peer_dir``: the peers' build directory (``--isobus-peer-dir``, env
  ``FIELDGRID_ISOBUS_PEER_DIR``, default ``build/isobus-peer``). The tier skips when the
  AgIsoStack++ archive is absent (env ``FIELDGRID_VENDOR_DIR``, default ``../shared/vendor``) or
  the peers were not built (``tools/build-isobus-peer.sh``); ``--no-skips`` turns that into a failure.
- ``isobus_channel``: the channel the peers use: ``udp_multicast:239.74.163.9`` (a group of its
  own, inside this run's private network namespace) when ``--can`` is udp_multicast, else
  ``--can`` itself (``socketcan:vcan0`` in the VM tier); ``--isobus-peer-can`` overrides.
- ``start_peer(kind, *args)``: starts ``isobus_<kind>_peer --can <channel> *args`` and returns a
  ``Peer``; every peer is stopped (by its PID) at teardown, and a failing test prints their output.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
from isobus_peer.peer import Peer, find_archive, missing_binaries, vendor_dir


@pytest.fixture(scope="session")
def isobus_peer_dir(request: pytest.FixtureRequest) -> Path:
    if find_archive() is None:
        pytest.skip(f"AgIsoStack++ archive not found at {vendor_dir()}")
    build = Path(request.config.getoption("--isobus-peer-dir"))
    missing = missing_binaries(build)
    if missing:
        pytest.skip(f"isobus peers not built (tools/build-isobus-peer.sh): "
                    f"{', '.join(missing)} missing in {build}")
    return build


@pytest.fixture(scope="session")
def isobus_channel(request: pytest.FixtureRequest) -> str:
    explicit = request.config.getoption("--isobus-peer-can")
    if explicit:
        return str(explicit)
    can = str(request.config.getoption("--can"))
    return "udp_multicast:239.74.163.9" if can.startswith("udp_multicast") else can


@pytest.fixture
def start_peer(request: pytest.FixtureRequest, isobus_peer_dir: Path, isobus_channel: str
               ) -> Iterator[Callable[..., Peer]]:
    started: list[Peer] = []

    def start(kind: str, *args: object) -> Peer:
        binary = isobus_peer_dir / f"isobus_{kind}_peer"
        peer = Peer([binary, "--can", isobus_channel, *map(str, args)])
        started.append(peer)
        return peer

    yield start
    for peer in reversed(started):
        peer.stop()
    failed = getattr(request.node, "report_call", None)
    if failed is not None and failed.failed:
        print("\n".join(p.describe() for p in started))
