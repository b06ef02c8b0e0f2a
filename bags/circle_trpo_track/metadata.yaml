rosbag2_bagfile_information:
  compression_format: ''
  compression_mode: ''
  custom_data:
    controller: trpo_track
    graph: lockstep 0.1 s, sim time 0-14 s
    made_by: .venv/bin/python tools/record_bags.py
    policy_sha256: c4f8d45a40a194af0d6d53733ab5bbfe88f0cab1c0b836a6a34a75be9bc96a49
    rms_m: '0.00409092'
    trajectory: circle
  duration:
    nanoseconds: 14000000000
  files:
  - duration:
      nanoseconds: 14000000000
    message_count: 423
    path: circle_trpo_track_0.mcap
    starting_time:
      nanoseconds_since_epoch: 0
  message_count: 423
  relative_file_paths:
  - circle_trpo_track_0.mcap
  ros_distro: rosbags
  starting_time:
    nanoseconds_since_epoch: 0
  storage_identifier: mcap
  topics_with_message_count:
  - message_count: 141
    topic_metadata:
      name: /cdpr/state
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: cdpr_msgs/msg/EndEffectorState
      type_description_hash: RIHS01_45c36f48f9299036582d39bddae36ad95b763c0b821702ede8334f30c4f69c27
  - message_count: 141
    topic_metadata:
      name: /cdpr/setpoint
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: transient_local
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: cdpr_msgs/msg/TrajectorySetpoint
      type_description_hash: RIHS01_434ec79ceb0ba8b6ae595f73efaf6cfc479788c9596160d1cc327fca4463ecfc
  - message_count: 141
    topic_metadata:
      name: /cdpr/cable_forces
      offered_qos_profiles:
      - avoid_ros_namespace_conventions: false
        deadline:
          nsec: 854775807
          sec: 9223372036
        depth: 0
        durability: volatile
        history: unknown
        lifespan:
          nsec: 854775807
          sec: 9223372036
        liveliness: automatic
        liveliness_lease_duration:
          nsec: 854775807
          sec: 9223372036
        reliability: reliable
      serialization_format: cdr
      type: cdpr_msgs/msg/CableForces
      type_description_hash: RIHS01_181984d33e4afd3f481731354f2dea251331757a5b1930558f216b767387055d
  version: 9
