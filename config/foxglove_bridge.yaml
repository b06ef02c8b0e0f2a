# foxglove_bridge: only what differs from the defaults in cdpr_ros/nodes/foxglove_bridge.py's
# PARAMETERS table (127.0.0.1:8765, /diagnostics and /cdpr/.* bridged, the scene at 10 Hz with a
# 5 s trail and 60 s of reference, every node's parameters, the trajectory and sim Trigger
# services): nothing, so far. Serving other machines is host: 0.0.0.0 (no authentication:
# anyone who reaches the port can set parameters and call the e-stop services).
foxglove_bridge:
  ros__parameters: {}
