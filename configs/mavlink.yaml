# MAVLink ids and rates for dmtrack-companion (use with --config configs/mavlink.yaml; flags win).
sysid: 1                 # the companion uses the vehicle's system id
compid: 100              # MAV_COMP_ID_CAMERA
autopilot: [1, 1]        # telemetry and heartbeats are taken from this sender only
gimbal: [1, 154]         # GIMBAL_DEVICE_ATTITUDE_STATUS is taken from this sender only
allowed_senders: [255, 245]  # control commands besides the own autopilot: 255 QGC/MAVProxy/Mission Planner, 245 MAVSDK
heartbeat_type: camera   # camera (ArduPilot CAMx_TYPE=5 finds it) | onboard_controller (CAMx_TRK_ENABLE forwards to it)
beacon_sysid: 2          # follow beacon's own sysid: set ArduPilot FOLL_SYSID to it
status_hz: 10.0          # CAMERA_TRACKING_IMAGE_STATUS rate (MAV_CMD_SET_MESSAGE_INTERVAL overrides)
require_signing: false   # true: drop unsigned commands (give signing_key: path/to/key)
follow: "off"            # off | gimbal | vehicle
lost_timeout_s: 3.0      # the selection is released after its target is lost this long
telemetry:               # mav.telemetry.TelemetryConfig fields (autopilot/gimbal above win)
  smooth_attitude: true  # smooth samples before interpolating: window chosen from the data, gyro-aided
  smooth_rates: true     # the ATTITUDE body rates carry the fast motion (vibration is kept)
  smooth_position: true
  smooth_gimbal: true
