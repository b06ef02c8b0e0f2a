# State of the end effector of a cable-driven parallel robot (point mass), REP 103 units.

# stamp: time the state was sampled; frame_id: the world frame the exit points are given in.
std_msgs/Header header

# End-effector position, metres (m), in header.frame_id.
geometry_msgs/Point position

# End-effector linear velocity, metres per second (m/s), in header.frame_id.
geometry_msgs/Vector3 velocity

# Cable lengths from each exit point to the end effector, metres (m), cable order.
float64[] cable_lengths

# Cable tensions actually applied to the plant over the last period, newtons (N), cable order.
float64[] tensions
