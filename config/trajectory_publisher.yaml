trajectory_publisher:
  ros__parameters:
    trajectory: circle              # circle | spiral1 | spiral2 | point | hold
    mode: timed                     # timed | waypoint
    period: 0.0                     # s, 0 = default (circle 10, spirals 30, point/hold 5)
    ramp: 2.0                       # s, smooth start
    centre: [0.0, 0.0, 1.0]         # m
    radius: 0.0                     # m, 0 = the paper's
    points: 0                       # 0 = the paper's
    goal: [0.3, 0.3, 1.2]           # m, point / hold
    rate: 50.0                      # Hz (timed)
    tolerance: 0.01                 # m per axis (waypoint)
    waypoint_budget: 3.2            # s per waypoint (waypoint)
    running: true
    sync_to_state: false            # lockstep
    frame_id: world
