"""Launch the stack on a full ROS 2 Jazzy install (`ros2 launch bezier_leap demo.launch.py`):
planner_node, hw_bridge (MuJoCo, lockstep by default) and controller_node with their parameter
files from share/bezier_leap/config, plus the recorder. Then request a plan, e.g.
`ros2 service call /planner/plan bezier_leap_msgs/srv/PlanTrajectory "{task: leap}"`: the
controller takes the latched plan (/planner/trajectory) and starts it on /controller/start.

`bezier_leap demo` does the same from the venv without `launch`, and also resets the bridge to
the plan's initial state, starts the plan and prints the summary.
"""
import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument
from launch.conditions import IfCondition
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node


def generate_launch_description():
    config = os.path.join(get_package_share_directory("bezier_leap"), "config")
    mode = LaunchConfiguration("mode")
    driver = LaunchConfiguration("driver")
    return LaunchDescription([
        DeclareLaunchArgument("mode", default_value="lockstep", description="lockstep | realtime"),
        DeclareLaunchArgument("driver", default_value="mujoco", description="mujoco | udp"),
        DeclareLaunchArgument("record", default_value="true", description="start the recorder"),
        Node(package="bezier_leap", executable="planner_node", name="planner", output="screen",
             parameters=[{"prebuild_tasks": ["leap"]}]),
        Node(package="bezier_leap", executable="hw_bridge", name="hw_bridge", output="screen",
             parameters=[os.path.join(config, "bridge.yaml"), {"mode": mode, "driver": driver}]),
        Node(package="bezier_leap", executable="controller_node", name="controller", output="screen",
             # this launch hands the planner's latched plan to the controller: the topic source is
             # configured here explicitly (the controller's default takes plans only by service)
             parameters=[os.path.join(config, "controller.yaml"), {"mode": mode, "plan_source": "both"}]),
        Node(package="bezier_leap", executable="recorder", name="recorder", output="screen",
             condition=IfCondition(LaunchConfiguration("record"))),
    ])
