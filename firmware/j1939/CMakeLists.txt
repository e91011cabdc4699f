fg_module(fg_j1939 SOURCES address_claimer.cc heartbeat.cc DEPS fg_core fg_bus)
fg_test(fg_j1939_test SOURCES id_test.cc address_claimer_test.cc heartbeat_test.cc DEPS fg_j1939)
