# bag_player: replay a bag into a live graph, e.g. only the recorded setpoints:
#   bag_player --ros-args --params-file config/bag_player.yaml -p bag:=runs/bags/exp1
bag_player:
  ros__parameters:
    bag: ""                      # bag folder, or a single .mcap / .db3 file
    topics: ["/cdpr/setpoint"]   # [] would play every topic of the bag
    # remap: ["/cdpr/setpoint:=/cdpr/replayed_setpoint"]   # 'from:=to' each
    rate: 1.0
    loop: false
    start_offset: 0.0            # s after the first message
    duration: 0.0                # s to play (0 = to the end)
    clock: false                 # publish /clock (rosgraph_msgs/Clock) with the bag time
    clock_rate: 100.0            # Hz; 0 = one /clock before each message
    start_paused: false          # then ~/resume starts it; ~/pause pauses
    exit_when_done: true
    wait_for_subscribers: 1      # start once each replayed topic has a subscriber
