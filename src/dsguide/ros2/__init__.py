"""dsguide on a ROS 2 graph: the guidance as an rclpy node (``dsguide ros2``), and a simulated device node.

Needs rclpy: a sourced ROS 2 installation (Humble, Jazzy, ...) or the wheels PyPI carries
(``pip install "dsguide[ros2]"``: rclpy, Fast DDS and the message packages of Jazzy). Nothing else
in dsguide imports this package; importing it without rclpy raises an ``ImportError`` that says so.

* :class:`GuidanceNode` -- the device's pose in, the guidance wrench out (``geometry_msgs/WrenchStamped``
  and the ``std_msgs/Float64MultiArray`` command of ``forcedimension_ros2``), the remote robot's target
  pose (eq. 6) out, the robot's measured pose in; services start and stop a trial, record a
  demonstration and refine the model (Algorithm 1). ``docs/ros2.md`` has the graph, topics,
  parameters and QoS.
* :class:`LoopGuidanceNode` -- the other way to hold the device: it stays in dsguide's own loop (the
  simulated master or a Force Dimension device in the native loop, a Haply Inverse3), and the node
  publishes the remote robot's target, the force and the state, with the same services.
* :class:`SimulatedDeviceNode` -- the simulated master (and, optionally, a simulated person holding it)
  as a device driver on the graph: what the tests and the benchmark drive the node with.
"""

from __future__ import annotations

__all__ = ["DEVICE_QOS", "GuidanceNode", "LoopGuidanceNode", "SimulatedDeviceNode", "require_rclpy"]

_NAMES = {"GuidanceNode": "node", "DEVICE_QOS": "node", "LoopGuidanceNode": "loop_node", "SimulatedDeviceNode": "device_sim"}


def require_rclpy():
    """The ``rclpy`` module, or an ``ImportError`` that says how to get it."""
    try:
        import rclpy
    except ImportError as exc:
        raise ImportError(
            "dsguide's ROS 2 node needs rclpy: source your ROS 2 installation (e.g. `source /opt/ros/jazzy/setup.bash`) "
            f'or install the PyPI wheels with `pip install "dsguide[ros2]"` ({exc})'
        ) from exc
    return rclpy


def __getattr__(name: str):
    if name in _NAMES:
        require_rclpy()
        import importlib

        return getattr(importlib.import_module(f".{_NAMES[name]}", __name__), name)
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
