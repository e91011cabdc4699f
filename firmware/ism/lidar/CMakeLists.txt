# LiDAR ISMs (Eq. 3-6 downward model, planar ray model).
fg_module(fg_ism_lidar SOURCES lidar_downward.cc lidar_planar.cc DEPS fg_core fg_grid fg_ism fg_pose
          fg_sensor)
fg_test(fg_ism_lidar_test SOURCES lidar_downward_test.cc lidar_planar_test.cc DEPS fg_ism_lidar)
