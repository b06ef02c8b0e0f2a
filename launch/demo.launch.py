"""The ``make demo`` graph on a ROS 2 Jazzy install: ``ros2 launch cdpr_ros demo.launch.py``.

sim_node, pid_controller, the policy controller (node name = the policy), trajectory_publisher
and command_arbiter with ``share/cdpr_ros/config/demo.yaml``, and a bag_recorder of the same
topics as the demo's bag (cdpr_ros/orchestration/demo.py). ``make demo`` drives segments through
parameters; here the trajectory publisher runs the circle at once (``running:=false`` to hold),
and the controller is swapped with
``ros2 param set /command_arbiter active_controller ppo_residual``.

Arguments: ``robot`` (``sim``: sim_node; ``servo``: servo_driver, its bus as demo.yaml says,
plus state_estimator), ``policy`` (ppo_residual), ``rate`` (control rate, Hz), ``running``,
``record`` (true: record a bag) and ``bag`` (its folder; empty: ``rosbag2_<date-time>`` in the
cwd).
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import EqualsSubstitution, LaunchConfiguration
from launch_ros.actions import Node
from launch_ros.parameter_descriptions import ParameterValue

PACKAGE = 'cdpr_ros'


def generate_launch_description() -> LaunchDescription:
    params_file = os.path.join(get_package_share_directory(PACKAGE), 'config', 'demo.yaml')
    policy = LaunchConfiguration('policy')
    policy_name = ParameterValue(policy, value_type=str)
    rate = ParameterValue(LaunchConfiguration('rate'), value_type=float)
    # a list of strings from substitutions: each item a list (launch_ros joins each one)
    recorded = [['/cdpr/state'], ['/cdpr/odometry'], ['/cdpr/cable_forces'], ['/cdpr/setpoint'],
                ['/cdpr/active_controller'], ['/cdpr/pid/cable_forces'],
                ['/cdpr/', policy, '/cable_forces']]
    robot = LaunchConfiguration('robot')
    return LaunchDescription([
        DeclareLaunchArgument('robot', default_value='sim', choices=['sim', 'servo'],
                              description='robot side: sim_node, or servo_driver + '
                              'state_estimator'),
        DeclareLaunchArgument('policy', default_value='ppo_residual',
                              description='policy of the second controller (policies/)'),
        DeclareLaunchArgument('rate', default_value='10.0', description='control rate, Hz'),
        DeclareLaunchArgument('running', default_value='true',
                              description='publish the circle from the start'),
        DeclareLaunchArgument('record', default_value='true', description='record a bag'),
        DeclareLaunchArgument('bag', default_value='',
                              description="bag folder ('': rosbag2_<date-time> in the cwd)"),
        DeclareLaunchArgument('foxglove', default_value='true',
                              description='serve the live graph to the Foxglove app'),
        DeclareLaunchArgument('foxglove_port', default_value='8765',
                              description='its WebSocket port on 127.0.0.1'),
        Node(package=PACKAGE, executable='bag_recorder', output='screen',
             condition=IfCondition(LaunchConfiguration('record')),
             parameters=[{'topics': recorded, 'storage': 'mcap', 'repeat_transient_local': True,
                          'output': ParameterValue(LaunchConfiguration('bag'),
                                                   value_type=str)}]),
        Node(package=PACKAGE, executable='sim_node', output='screen',
             condition=IfCondition(EqualsSubstitution(robot, 'sim')),
             parameters=[params_file]),
        Node(package=PACKAGE, executable='servo_driver', output='screen',
             condition=IfCondition(EqualsSubstitution(robot, 'servo')),
             parameters=[params_file, {'autostart': True}]),
        Node(package=PACKAGE, executable='state_estimator', output='screen',
             condition=IfCondition(EqualsSubstitution(robot, 'servo')),
             parameters=[params_file]),
        Node(package=PACKAGE, executable='pid_controller', output='screen',
             parameters=[params_file, {'control_rate': rate}]),
        Node(package=PACKAGE, executable='policy_controller', name=policy, output='screen',
             parameters=[params_file, {
                 'policy': policy_name, 'controller_name': policy_name,
                 'output_topic': ['cdpr/', policy, '/cable_forces'], 'control_rate': rate}]),
        Node(package=PACKAGE, executable='trajectory_publisher', output='screen',
             parameters=[params_file, {'running': ParameterValue(
                 LaunchConfiguration('running'), value_type=bool)}]),
        Node(package=PACKAGE, executable='command_arbiter', output='screen',
             parameters=[params_file, {'controllers': [['pid'], [policy]]}]),
        Node(package=PACKAGE, executable='foxglove_bridge', output='screen',
             condition=IfCondition(LaunchConfiguration('foxglove')),
             parameters=[{'port': ParameterValue(LaunchConfiguration('foxglove_port'),
                                                 value_type=int)}]),
    ])
