# CAN transport: the CanPort contract and its backends (SocketCAN, python-can udp_multicast, fake);
# the serial port of a GNSS receiver (NMEA 0183).
fg_module(fg_bus
  SOURCES channel_spec.cc msgpack_frame.cc socketcan_port.cc udp_multicast_port.cc serial_port.cc
  DEPS fg_core)

# Pure unit tests: no sockets except the SocketCAN open-failure check.
fg_test(fg_bus_test
  SOURCES channel_spec_test.cc msgpack_frame_test.cc socketcan_port_test.cc fake_can_port_test.cc
  DEPS fg_bus)

# Multicast tests: each test process moves itself into a private network namespace holding only
# `lo` before it opens a socket (and skips if it cannot), so nothing reaches a real network.
fg_test(fg_bus_udp_test SOURCES udp_multicast_port_test.cc DEPS fg_bus)

# The serial port over pseudo-terminal pairs (posix_openpt: no hardware).
fg_test(fg_bus_serial_test SOURCES serial_port_test.cc DEPS fg_bus)

# Bus-load meter and token bucket (pure arithmetic on injected time); own binary: it counts
# heap allocations.
target_sources(fg_bus PRIVATE bus_load.cc)
fg_test(fg_bus_load_test SOURCES bus_load_test.cc DEPS fg_bus)
