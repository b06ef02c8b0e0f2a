"""cdpr_ros: control stack for a cable-driven parallel robot (ROS-free core + ROS 2 nodes)."""

__version__ = "0.1.0"
