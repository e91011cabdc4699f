# CANopen slave (CiA 301): NMT, heartbeat producer, SDO server; the object dictionary is the
# application's (app/config_objects).
fg_module(fg_canopen SOURCES sdo_server.cc node.cc DEPS fg_bus fg_core)

fg_test(fg_canopen_test SOURCES sdo_server_test.cc node_test.cc DEPS fg_canopen)
