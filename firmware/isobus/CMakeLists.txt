# The ISOBUS working-set clients: the VT client (ISO 11783-6; docs/isobus-vt.md).
fg_module(fg_isobus SOURCES vt_client.cc ddop.cc tc_client.cc DEPS fg_bus fg_core fg_io fg_j1939)
# Own binary: it counts heap allocations (core/allocation_counter_test_support.h) while connected.
fg_test(fg_isobus_vt_client_test SOURCES vt_client_test.cc DEPS fg_isobus)
fg_test(fg_isobus_tc_client_test SOURCES tc_client_test.cc DEPS fg_isobus)
