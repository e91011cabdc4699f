# The implement's footprint, and the geometry, splat and patch set every sensor ISM shares.
fg_module(fg_ism SOURCES implement_footprint.cc geometry.cc DEPS fg_core fg_grid fg_pose)
fg_test(fg_ism_test SOURCES implement_footprint_test.cc DEPS fg_ism)

# LiDAR ISMs (Eq. 3-6 downward model, planar ray model). Header-only use of pose/pose.h.
fg_module(fg_ism_lidar SOURCES lidar_downward.cc lidar_planar.cc DEPS fg_core fg_grid fg_ism fg_sensor)
fg_test(fg_ism_lidar_test SOURCES lidar_downward_test.cc lidar_planar_test.cc DEPS fg_ism_lidar)

# Inverse particle filter for ambiguous cone sensors (ultrasonic / IR, paper III.A.3, Fig. 10).
fg_module(fg_ism_ultrasonic SOURCES ultrasonic_ipf.cc DEPS fg_core fg_grid fg_sensor)
fg_test(fg_ism_ultrasonic_test SOURCES ultrasonic_ipf_test.cc DEPS fg_ism_ultrasonic)

# Camera ISMs (Eq. 7 IPM with cut-off, bounding-box blobs, Eq. 8 contradicting IPM); docs/camera.md.
fg_module(fg_ism_camera SOURCES camera_model.cc camera_ipm.cc camera_bbox.cc camera_contradicting.cc
          DEPS fg_core fg_grid fg_ism fg_sensor)
fg_test(fg_ism_camera_test SOURCES camera_model_test.cc camera_ipm_test.cc camera_bbox_test.cc
        camera_contradicting_test.cc camera_nomalloc_test.cc DEPS fg_ism_camera)
