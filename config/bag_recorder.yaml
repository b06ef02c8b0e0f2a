# bag_recorder: record an experiment of the cdpr graph.
#   bag_recorder --ros-args --params-file config/bag_recorder.yaml -p output:=runs/bags/exp1
bag_recorder:
  ros__parameters:
    output: ""                   # bag folder to create; "" = rosbag2_<date-time> in the cwd
    topics: ["/cdpr/state", "/cdpr/cable_forces", "/cdpr/setpoint"]
    regex: ""                    # also topics matching this (re.fullmatch), e.g. "/cdpr/.*"
    all: false                   # every (non-hidden) topic, discovered as it appears
    storage: mcap                # mcap | sqlite3
    compression: none            # none | zstd (MCAP chunks / sqlite3 per message)
    paused: false                # start paused; ~/pause, ~/resume services
    max_bag_duration: 10.0       # s per split (0 = none): a kill -9 loses at most this much
    max_bag_size: 0              # bytes of message data per split (0 = none)
    discovery_period: 0.1        # s between polls of the graph for new topics
