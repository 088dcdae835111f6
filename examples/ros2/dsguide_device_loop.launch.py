"""Launch dsguide with the haptic device in its own loop and the robot's target on ROS 2 for a Cartesian controller.

    ros2 launch examples/ros2/dsguide_device_loop.launch.py device:=forcedimension target_topic:=/target_frame

The other way to hold the device (``docs/ros2.md``, setup (a)): the device stays in dsguide's loop
(``forcedimension``: an Omega.3 in the native real-time loop, the SDK found through FDSDK; ``haply``:
an Inverse3 through the Inverse Service; ``sim``: the simulated master held by a simulated person),
and the node publishes the remote robot's target (eq. 6, ``geometry_msgs/PoseStamped``) at 1 kHz for
a Cartesian controller, e.g. the ``target_frame`` topic of cartesian_controllers' motion controller,
and reads the robot's measured pose back for the goal and the collisions. Needs a sourced ROS 2 and
dsguide installed in the same Python.
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess
from launch.substitutions import LaunchConfiguration


def generate_launch_description():
    device = LaunchConfiguration("device")
    controller = LaunchConfiguration("controller")
    scene = LaunchConfiguration("scene")
    target = LaunchConfiguration("target_topic")
    robot_pose = LaunchConfiguration("robot_pose_topic")
    guidance = ExecuteProcess(
        cmd=[
            "dsguide", "ros2", "--realtime", "auto", "--device", device, "--ros-args",
            "-p", ["controller:=", controller],
            "-p", ["scene:=", scene],
            "-p", ["robot_target_topic:=", target],
            "-p", ["robot_pose_topic:=", robot_pose],
            "-p", "robot_frame_id:=world",
            "-p", "target_rate_hz:=1000.0",
        ],
        output="screen",
        sigterm_timeout="5",  # the loop stops with zero force before dsguide exits
    )  # fmt: skip
    return LaunchDescription(
        [
            DeclareLaunchArgument("device", default_value="forcedimension", description="forcedimension, haply or sim"),
            DeclareLaunchArgument("controller", default_value="vsds", description="vsds, flow, impedance or free"),
            DeclareLaunchArgument("scene", default_value="default", description="a scene TOML file (default: the paper's task)"),
            DeclareLaunchArgument("target_topic", default_value="/target_frame", description="the Cartesian controller's target"),
            DeclareLaunchArgument("robot_pose_topic", default_value="/dsguide/robot_pose", description="the robot's pose"),
            guidance,
        ]
    )
