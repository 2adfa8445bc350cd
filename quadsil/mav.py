"""MAVLink numbers by their names, once: message ids and enums from pymavlink's common
dialect (the one source for the numbers), plus the physical constant MAVLink's units use.

Use `from quadsil.mav import mavlink` and `mavlink.MAV_RESULT_DENIED`, or the names below
(the ones more than one program uses), instead of a bare 2 or 4: a reader sees what is
meant, and a typo fails at import instead of on the wire.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink

# Standard gravity, m/s^2: MAVLink's mG unit (HIL_STATE_QUATERNION, RAW_IMU) and the 1 g of
# an accelerometer at rest. The plant's own g (the paper's 9.81) is a vehicle parameter.
G0_MPS2 = 9.80665

# --- message ids ---------------------------------------------------------------------------
MSG_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT
MSG_HIL_SENSOR = mavlink.MAVLINK_MSG_ID_HIL_SENSOR
MSG_HIL_GPS = mavlink.MAVLINK_MSG_ID_HIL_GPS
MSG_HIL_STATE_QUATERNION = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
MSG_HIL_ACTUATOR_CONTROLS = mavlink.MAVLINK_MSG_ID_HIL_ACTUATOR_CONTROLS
MSG_ODOMETRY = mavlink.MAVLINK_MSG_ID_ODOMETRY

# --- MAV_SEVERITY (STATUSTEXT) ---------------------------------------------------------------
SEV_EMERGENCY = mavlink.MAV_SEVERITY_EMERGENCY
SEV_ALERT = mavlink.MAV_SEVERITY_ALERT
SEV_CRITICAL = mavlink.MAV_SEVERITY_CRITICAL
SEV_ERROR = mavlink.MAV_SEVERITY_ERROR
SEV_WARNING = mavlink.MAV_SEVERITY_WARNING
SEV_NOTICE = mavlink.MAV_SEVERITY_NOTICE
SEV_INFO = mavlink.MAV_SEVERITY_INFO

# --- HEARTBEAT -----------------------------------------------------------------------------
MAV_TYPE_QUADROTOR = mavlink.MAV_TYPE_QUADROTOR
MAV_TYPE_GCS = mavlink.MAV_TYPE_GCS
MAV_AUTOPILOT_PX4 = mavlink.MAV_AUTOPILOT_PX4
MAV_AUTOPILOT_INVALID = mavlink.MAV_AUTOPILOT_INVALID
MAV_STATE_STANDBY = mavlink.MAV_STATE_STANDBY
MAV_STATE_ACTIVE = mavlink.MAV_STATE_ACTIVE
MAV_COMP_ID_AUTOPILOT1 = mavlink.MAV_COMP_ID_AUTOPILOT1
MAV_COMP_ID_MISSIONPLANNER = mavlink.MAV_COMP_ID_MISSIONPLANNER
MAV_STATE_CRITICAL = mavlink.MAV_STATE_CRITICAL

# --- MAV_RESULT (COMMAND_ACK) ----------------------------------------------------------------
MAV_RESULT_ACCEPTED = mavlink.MAV_RESULT_ACCEPTED
MAV_RESULT_TEMPORARILY_REJECTED = mavlink.MAV_RESULT_TEMPORARILY_REJECTED
MAV_RESULT_DENIED = mavlink.MAV_RESULT_DENIED
MAV_RESULT_UNSUPPORTED = mavlink.MAV_RESULT_UNSUPPORTED
MAV_RESULT_FAILED = mavlink.MAV_RESULT_FAILED
MAV_RESULT_IN_PROGRESS = mavlink.MAV_RESULT_IN_PROGRESS

# --- MAV_LANDED_STATE ------------------------------------------------------------------------
LANDED_UNDEFINED = mavlink.MAV_LANDED_STATE_UNDEFINED
LANDED_ON_GROUND = mavlink.MAV_LANDED_STATE_ON_GROUND
LANDED_IN_AIR = mavlink.MAV_LANDED_STATE_IN_AIR
LANDED_TAKEOFF = mavlink.MAV_LANDED_STATE_TAKEOFF
LANDED_LANDING = mavlink.MAV_LANDED_STATE_LANDING
