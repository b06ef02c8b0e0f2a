"""ament_python package cdpr_ros (the repo root); cdpr_msgs lives in msg_defs/ (ament_cmake)."""

from glob import glob

from setuptools import find_packages, setup

package_name = 'cdpr_ros'

setup(
    name=package_name,
    version='0.1.0',
    packages=find_packages(
        include=['cdpr_ros', 'cdpr_ros.*', 'sim_node', 'sim_node.*'],
        exclude=['tests', 'tests.*'],
    ),
    data_files=[
        ('share/ament_index/resource_index/packages', ['resource/' + package_name]),
        ('share/' + package_name, ['package.xml', 'LICENSE']),
        ('share/' + package_name + '/config',
         sorted(glob('config/*.yaml') + glob('config/*.xml'))),
        ('share/' + package_name + '/config/train', sorted(glob('config/train/*.yaml'))),
        ('share/' + package_name + '/policies',
         sorted(glob('policies/*.zip') + glob('policies/*.json') + glob('policies/*.npz')
                + glob('policies/*.onnx'))),
        ('share/' + package_name + '/launch', sorted(glob('launch/*.launch.py'))),
    ],
    install_requires=['setuptools'],
    zip_safe=True,
    maintainer='cdpr_ros maintainers',
    maintainer_email='cdpr-ros@example.org',
    description='ROS 2 control stack for a 4-cable cable-driven parallel robot.',
    license='Apache-2.0',
    entry_points={
        'console_scripts': [
            'sim_node = sim_node.sim_node:main',
            'pid_controller = cdpr_ros.nodes.pid_controller:main',
            'model_based_controller = cdpr_ros.nodes.model_based_controller:main',
            'box_model_based_controller = cdpr_ros.nodes.box_model_based_controller:main',
            'policy_controller = cdpr_ros.nodes.policy_controller:main',
            'trajectory_publisher = cdpr_ros.nodes.trajectory_publisher:main',
            'command_arbiter = cdpr_ros.nodes.command_arbiter:main',
            'bag_recorder = cdpr_ros.nodes.bag_recorder:main',
            'bag_player = cdpr_ros.nodes.bag_player:main',
            'state_estimator = cdpr_ros.nodes.state_estimator:main',
            'servo_driver = cdpr_ros.nodes.servo_driver:main',
            'foxglove_bridge = cdpr_ros.nodes.foxglove_bridge:main',
            'compose = cdpr_ros.nodes.compose:main',
            'cdpr-eval = cdpr_ros.cli.eval:main',
            'cdpr-train = cdpr_ros.cli.train:main',
            'cdpr-bag = cdpr_ros.cli.bag:main',
        ],
    },
)
