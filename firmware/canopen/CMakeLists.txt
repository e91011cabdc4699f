# CANopen (CiA 301) on the sensor bus: the ECU's own node (NMT slave, heartbeat producer, SDO
# server; the object dictionary is the application's, app/config_objects) and the sensor nodes
# it masters (NMT start, heartbeat consumer, TPDOs by their mapping).
fg_module(fg_canopen SOURCES sdo_server.cc node.cc remote_nodes.cc DEPS fg_bus fg_core)

fg_test(fg_canopen_test SOURCES sdo_server_test.cc node_test.cc remote_nodes_test.cc
        DEPS fg_canopen)
