# Safety state and summary of one car (topic `status`), published by its controller for the
# ground station, at 10 Hz and immediately on every change of state.

# Why the car is stopped (stop_reason).
uint8 REASON_NONE = 0
# Never armed since start: waiting for /master master_on false -> true.
uint8 REASON_NOT_ARMED = 1
# /master master_on = false (e-stop).
uint8 REASON_ESTOP = 2
# No /master heartbeat within the watchdog time.
uint8 REASON_MASTER_TIMEOUT = 3
# No sensor_data within the stale-data time.
uint8 REASON_SENSOR_STALE = 4
# The control loop missed too many ticks in a row.
uint8 REASON_LOOP_OVERRUN = 5
# The node is shutting down or caught an internal error.
uint8 REASON_FAULT = 6
# A follower lost the range or the bearing of the car ahead and braked itself to a stop
# (blind_stop.BlindStop); it stays stopped until a new car_command or a re-arm.
uint8 REASON_BLIND_STOP = 7
# The leader drove on dead reckoning (its GPS untrusted) for gps_dead_reckon seconds and braked
# itself to a stop; it stays stopped until a new car_command or a re-arm.
uint8 REASON_GPS_DEAD_RECKONING = 8

# Alarm bits (alarms), raised by the car's plausibility and cross checks.
uint32 ALARM_LIDAR_IMPLAUSIBLE = 1
uint32 ALARM_LIDAR_CAMERA_MISMATCH = 2
uint32 ALARM_CAMERA_LOST = 4
uint32 ALARM_GPS_IMPLAUSIBLE = 8
uint32 ALARM_COMMAND_REJECTED = 16

# Which range source the high level is using (range_source).
uint8 RANGE_NONE = 0
uint8 RANGE_LIDAR = 1
uint8 RANGE_CAMERA = 2
uint8 RANGE_FUSED = 3
uint8 RANGE_GPS = 4

# Stamp: time the status was computed. frame_id: the car's namespace without the slash (bb1).
std_msgs/Header header

# true: the car may move (armed and no stop condition).
bool armed

# true: the motors are at neutral PWM now.
bool stopped

# true: a stop is latched; the car will not move again until re-armed by /master false -> true.
bool latched

# Why the car is stopped (REASON_*), and a human-readable detail.
uint8 stop_reason
string stop_detail

# Active alarm bits (ALARM_*), 0 when none.
uint32 alarms

# Range source in use (RANGE_*).
uint8 range_source

# Measured forward speed (mean of the wheel speeds), metres per second.
float32 speed

# Estimated distance to the car ahead (or to the path goal point on the leader), metres; NaN if none.
float32 distance

# Lateral distance from the reference path, metres; NaN when not following a path.
float32 path_error

# Commanded forward speed, metres per second.
float32 command_velocity

# Duration of the last control tick and worst over the last second, milliseconds.
float32 tick_duration_ms
float32 tick_duration_max_ms

# Control ticks missed since start.
uint32 missed_ticks

# Age of the last message on each input, seconds; +inf when never received.
float32 master_age
float32 sensor_age
float32 camera_age
float32 command_age
