# bag_player: replay a bag into a live graph, e.g. only the recorded setpoints:
#   bag_player --ros-args --params-file config/bag_player.yaml -p bag:=runs/bags/exp1
# Only what differs from the defaults in bag_player's parameter table (README, "bag_player");
# e.g. remap: ["/cdpr/setpoint:=/cdpr/replayed_setpoint"], rate: 2.0, loop: true, clock: true
bag_player:
  ros__parameters:
    topics: ["/cdpr/setpoint"]   # [] plays every topic of the bag
    wait_for_subscribers: 1      # start once each replayed topic has a subscriber
