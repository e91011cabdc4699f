# Measurement types as the sensors deliver them (LiDAR scan, label image, detection list, range
# reading): what the sensor-bus decoders produce and the ISMs consume. Header-only.
fg_module(fg_sensor DEPS fg_core)
