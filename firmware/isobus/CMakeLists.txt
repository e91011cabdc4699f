# The ISOBUS working-set clients: the VT client (ISO 11783-6; docs/isobus-vt.md) and the TC
# client (ISO 11783-10; docs/isobus-tc.md), on their shared connection steps.
fg_module(fg_isobus SOURCES connection_steps.cc vt_client.cc ddop.cc tc_client.cc
          DEPS fg_bus fg_core fg_io fg_j1939)
fg_test(fg_isobus_connection_steps_test SOURCES connection_steps_test.cc DEPS fg_isobus)
# Own binary: it counts heap allocations (core/allocation_counter_test_support.h) while connected.
fg_test(fg_isobus_vt_client_test SOURCES vt_client_test.cc DEPS fg_isobus)
fg_test(fg_isobus_tc_client_test SOURCES tc_client_test.cc DEPS fg_isobus)
