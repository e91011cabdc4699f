# Inverse sensor models. This folder: the geometry, splat and patch set every sensor ISM shares;
# each sub-folder is one ISM target.
fg_module(fg_ism SOURCES geometry.cc DEPS fg_core fg_grid fg_pose)
add_subdirectory(lidar)
add_subdirectory(camera)
add_subdirectory(ultrasonic)
add_subdirectory(implement)
