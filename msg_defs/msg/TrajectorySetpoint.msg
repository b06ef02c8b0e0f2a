# Reference for the end effector of a cable-driven parallel robot, REP 103 units.

# stamp: time the setpoint is valid for; frame_id: world frame of the position.
std_msgs/Header header

# Desired position, metres (m).
geometry_msgs/Point position

# Desired velocity, metres per second (m/s); zero for a waypoint or hold.
geometry_msgs/Vector3 velocity

# Desired acceleration, metres per second squared (m/s^2); zero for a waypoint or hold.
geometry_msgs/Vector3 acceleration

# Name of the trajectory (e.g. "circle", "spiral1", "spiral2", "point", "hold").
string trajectory

# Index of the waypoint (waypoint mode) or of the sample (timed mode), from 0.
uint32 index

# Segment counter: increments each time the trajectory is (re)started.
uint32 segment

# True on the last setpoint of the trajectory (the reference holds it afterwards).
bool final
