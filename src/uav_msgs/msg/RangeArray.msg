# The ten ultrasonic rangers of one control step, in one message.
#
# Index (constants below): 0 top (+z), 1 bottom (-z), 2..9 around the hull in the body xy-plane
# at yaw 0, 45, ..., 315 deg counter-clockwise from +x (base_link, FLU). Each entry is a
# sensor_msgs/Range of radiation_type ULTRASOUND, max_range 3 m, field_of_view the cone's full
# angle; range = +inf when nothing is within max_range (REP 117).

uint8 MESSAGE_VERSION=1
uint8 SENSOR_COUNT=10
uint8 TOP=0
uint8 BOTTOM=1
uint8 AROUND_FIRST=2

# stamp = control step [sim time]; frame_id base_link
std_msgs/Header header
# per-sensor readings; each header.frame_id names the sensor frame (e.g. range_top) [m]
sensor_msgs/Range[10] ranges
