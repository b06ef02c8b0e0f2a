# bag_recorder: record an experiment of the cdpr graph.
#   bag_recorder --ros-args --params-file config/bag_recorder.yaml -p output:=runs/bags/exp1
# Only what differs from the defaults in bag_recorder's parameter table (README, "bag_recorder");
# e.g. regex: "/cdpr/.*", all: true, storage: sqlite3, compression: zstd, max_bag_duration: 60.0,
# repeat_transient_local: true (each split then has the latched setpoint, as the demo's bag does)
bag_recorder:
  ros__parameters:
    topics: ["/cdpr/state", "/cdpr/cable_forces", "/cdpr/setpoint"]
