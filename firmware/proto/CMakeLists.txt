fg_module(fg_proto SOURCES messages.cc navigation.cc fast_packet.cc lidar_frames.cc nmea0183.cc
          camera_frames.cc
          DEPS fg_core fg_bus fg_j1939 fg_sensor)
fg_test(fg_proto_test SOURCES messages_test.cc DEPS fg_proto)
fg_test(fg_proto_navigation_test SOURCES navigation_test.cc DEPS fg_proto)
fg_test(fg_proto_fast_packet_test SOURCES fast_packet_test.cc DEPS fg_proto)
fg_test(fg_proto_lidar_frames_test SOURCES lidar_frames_test.cc DEPS fg_proto)
fg_test(fg_proto_camera_frames_test SOURCES camera_frames_test.cc DEPS fg_proto)
fg_test(fg_proto_nmea0183_test SOURCES nmea0183_test.cc DEPS fg_proto)
