"""Launch a Force Dimension device through forcedimension_ros2 and dsguide's guidance on it.

    ros2 launch examples/ros2/dsguide_forcedimension.launch.py controller:=vsds scene:=/path/to/scene.toml

Needs a sourced ROS 2 with ``fd_bringup`` (github.com/ICube-Robotics/forcedimension_ros2) and dsguide
installed in the same Python (``pip install dsguide``; ``dsguide ros2 --help``). The driver publishes
the handle's pose on /fd/ee_pose and takes the force on /fd/fd_controller/commands at 1 kHz, which are
dsguide's defaults; ``docs/ros2.md`` lists every parameter.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, IncludeLaunchDescription
from launch.launch_description_sources import PythonLaunchDescriptionSource
from launch.substitutions import LaunchConfiguration, PathJoinSubstitution
from launch_ros.substitutions import FindPackageShare


def generate_launch_description():
    controller = LaunchConfiguration("controller")
    scene = LaunchConfiguration("scene")
    log_dir = LaunchConfiguration("log_dir")
    driver = IncludeLaunchDescription(
        PythonLaunchDescriptionSource(PathJoinSubstitution([FindPackageShare("fd_bringup"), "launch", "fd.launch.py"]))
    )
    guidance = ExecuteProcess(
        cmd=[
            "dsguide", "ros2", "--realtime", "auto", "--ros-args",
            "-p", ["controller:=", controller],
            "-p", ["scene:=", scene],
            "-p", ["log_dir:=", log_dir],
            "-p", "pose_topic:=/fd/ee_pose",
            "-p", "command_topic:=/fd/fd_controller/commands",
            "-p", "frame_id:=fd_base",
            "-p", "stale_timeout_s:=0.02",
        ],
        output="screen",
        sigterm_timeout="5",  # dsguide publishes a zero force before it exits
    )  # fmt: skip
    return LaunchDescription(
        [
            DeclareLaunchArgument("controller", default_value="vsds", description="vsds, flow, impedance or free"),
            DeclareLaunchArgument("scene", default_value="default", description="a scene TOML file (default: the paper's task)"),
            DeclareLaunchArgument("log_dir", default_value="dsguide-ros2", description="folder of the trial logs"),
            driver,
            guidance,
        ]
    )
