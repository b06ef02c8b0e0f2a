"""The ROS 2 side of the product: topic/QoS contract, conversions, parameters, node runner.

Everything here imports rclpy or message packages; the core subpackages (model, reference,
control, rl, evaluation, bags) never import from here.
"""
