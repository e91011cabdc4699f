fg_module(fg_j1939 SOURCES address_claimer.cc heartbeat.cc DEPS fg_core fg_bus)
fg_test(fg_j1939_test SOURCES id_test.cc address_claimer_test.cc heartbeat_test.cc DEPS fg_j1939)
target_sources(fg_j1939 PRIVATE transport.cc)
# Own binary: it counts heap allocations (core/allocation_counter_test_support.h) in poll/on_frame.
fg_test(fg_j1939_transport_test SOURCES transport_test.cc DEPS fg_j1939)
# DM1 fault table / schedule and Request / Acknowledgement handling (pure, no sockets); own
# binaries: each counts heap allocations (core/allocation_counter_test_support.h).
target_sources(fg_j1939 PRIVATE diagnostics.cc request.cc)
fg_test(fg_j1939_diagnostics_test SOURCES diagnostics_test.cc DEPS fg_j1939)
fg_test(fg_j1939_request_test SOURCES request_test.cc DEPS fg_j1939)
