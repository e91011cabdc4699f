# Camera ISMs (Eq. 7 IPM with cut-off, bounding-box blobs, Eq. 8 contradicting IPM); docs/camera.md.
fg_module(fg_ism_camera SOURCES camera_model.cc camera_ipm.cc camera_bbox.cc camera_contradicting.cc
          DEPS fg_core fg_grid fg_ism fg_pose fg_sensor)
fg_test(fg_ism_camera_test SOURCES camera_model_test.cc camera_ipm_test.cc camera_bbox_test.cc
        camera_contradicting_test.cc camera_nomalloc_test.cc DEPS fg_ism_camera)
