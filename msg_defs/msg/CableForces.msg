# Cable tension command for a cable-driven parallel robot, one entry per cable.
# Cables only pull: a valid command has 0 <= tensions[i] <= the robot's tension limit.
# The robot holds the last valid command (zero-order hold) until the next one arrives.

# stamp: stamp of the EndEffectorState the command was computed from (not the send time),
#        so latency and staleness can be measured at the robot.
# frame_id: unused for tensions; left empty or the robot base frame.
std_msgs/Header header

# Cable tensions, newtons (N), in cable order (cable 1 first). Length = number of cables.
float64[] tensions

# Name of the controller that produced the command (e.g. "pid", "policy"); informative.
string controller
