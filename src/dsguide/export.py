"""Trial logs as MCAP and rosbag2 files, in standard ROS 2 message types (``dsguide export``; extra ``ros``).

Topics (one message per log row, stamped with the row's time; 2-D logs fill the task's axes, by
default y and z, the paper's plane):

========================  ===============================  ==========================================
topic                     type                             content
========================  ===============================  ==========================================
``/master/pose``          ``geometry_msgs/msg/PoseStamped``   master handle position ``xm`` [m]
``/master/twist``         ``geometry_msgs/msg/TwistStamped``  master velocity ``vm`` [m/s]
``/robot/pose``           ``geometry_msgs/msg/PoseStamped``   remote robot position ``xr`` [m]
``/robot/twist``          ``geometry_msgs/msg/TwistStamped``  remote robot velocity ``vr`` [m/s]
``/master/guidance_force``  ``geometry_msgs/msg/WrenchStamped`` controller force ``uc`` [N]
``/master/human_force``   ``geometry_msgs/msg/WrenchStamped``  operator force ``uh`` [N]
``/guidance/active``      ``std_msgs/msg/Bool``             guidance on (inside the tunnel)
``/guidance/closeness``   ``std_msgs/msg/Float64``          ``omega_max``
``/guidance/k_perp``      ``std_msgs/msg/Float64``          perpendicular stiffness [N/m]
``/guidance/fault``       ``std_msgs/msg/Int32``            fault bits
``/dsguide/meta``         ``std_msgs/msg/String``           the log's ``# meta:`` JSON (once)
========================  ===============================  ==========================================

MCAP files are written with ``mcap`` and ``mcap-ros2-support`` (schemas in ``ros2msg``, CDR data:
Foxglove and PlotJuggler open them); rosbag2 folders with ``rosbags`` (sqlite3 storage, as ``ros2 bag``
records by default). No ROS installation (``rclpy``) is needed.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np

from .errors import UserError
from .teleop.trial import TrialLog

__all__ = ["FORMATS", "MSGDEFS", "TOPICS", "export_log", "messages", "sample_count"]

FORMATS = ("mcap", "rosbag2")
FRAME = "task"
"""``header.frame_id`` of every stamped message (the scene's robot frame)."""

_TIME = "int32 sec\nuint32 nanosec"
_HEADER = "builtin_interfaces/Time stamp\nstring frame_id"
_VEC = "float64 x\nfloat64 y\nfloat64 z"
_PARTS = {
    "builtin_interfaces/Time": _TIME,
    "std_msgs/Header": _HEADER,
    "geometry_msgs/Point": _VEC,
    "geometry_msgs/Vector3": _VEC,
    "geometry_msgs/Quaternion": "float64 x 0\nfloat64 y 0\nfloat64 z 0\nfloat64 w 1",
    "geometry_msgs/Pose": "geometry_msgs/Point position\ngeometry_msgs/Quaternion orientation",
    "geometry_msgs/Twist": "geometry_msgs/Vector3 linear\ngeometry_msgs/Vector3 angular",
    "geometry_msgs/Wrench": "geometry_msgs/Vector3 force\ngeometry_msgs/Vector3 torque",
}
_TOP = {
    "geometry_msgs/msg/PoseStamped": (
        "std_msgs/Header header\ngeometry_msgs/Pose pose",
        ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Pose", "geometry_msgs/Point", "geometry_msgs/Quaternion"],
    ),
    "geometry_msgs/msg/TwistStamped": (
        "std_msgs/Header header\ngeometry_msgs/Twist twist",
        ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Twist", "geometry_msgs/Vector3"],
    ),
    "geometry_msgs/msg/WrenchStamped": (
        "std_msgs/Header header\ngeometry_msgs/Wrench wrench",
        ["std_msgs/Header", "builtin_interfaces/Time", "geometry_msgs/Wrench", "geometry_msgs/Vector3"],
    ),
    "std_msgs/msg/Bool": ("bool data", []),
    "std_msgs/msg/Float64": ("float64 data", []),
    "std_msgs/msg/Int32": ("int32 data", []),
    "std_msgs/msg/String": ("string data", []),
}
SEPARATOR = "=" * 80
MSGDEFS = {
    name: "\n".join([body, *(f"{SEPARATOR}\nMSG: {dep}\n{_PARTS[dep]}" for dep in deps)]) for name, (body, deps) in _TOP.items()
}
"""ROS 2 message definitions (``ros2msg``, dependencies appended) of the exported types."""
TOPICS = {
    "/master/pose": "geometry_msgs/msg/PoseStamped",
    "/master/twist": "geometry_msgs/msg/TwistStamped",
    "/robot/pose": "geometry_msgs/msg/PoseStamped",
    "/robot/twist": "geometry_msgs/msg/TwistStamped",
    "/master/guidance_force": "geometry_msgs/msg/WrenchStamped",
    "/master/human_force": "geometry_msgs/msg/WrenchStamped",
    "/guidance/active": "std_msgs/msg/Bool",
    "/guidance/closeness": "std_msgs/msg/Float64",
    "/guidance/k_perp": "std_msgs/msg/Float64",
    "/guidance/fault": "std_msgs/msg/Int32",
    "/dsguide/meta": "std_msgs/msg/String",
}


def _axes(log: TrialLog, axes) -> list[int]:
    if axes is None:
        axes = ("y", "z") if log.dim == 2 else ("x", "y", "z")[: log.dim]
    bad = [a for a in axes if a not in ("x", "y", "z")]
    if bad:
        raise UserError(f"export: unknown axis name(s) {bad}; axes are x, y and z (e.g. --axes y,z)")
    idx = ["xyz".index(a) for a in axes]
    if len(idx) != log.dim or len(set(idx)) != len(idx):
        raise UserError(f"export: axes {list(axes)} do not name {log.dim} distinct axes among x, y, z")
    return idx


INT32_MAX = 2**31 - 1


def _check_fits(log: TrialLog) -> None:
    """Every message field fits its ROS 2 type: a stamp's ``sec`` is an int32 (times in [0, 2**31) s), the
    fault an int32. Refused with the first row that does not, instead of clamping or failing half-way."""
    t = np.asarray(log.t, dtype=float)
    bad = np.flatnonzero(~np.isfinite(t) | (t < 0) | (t >= INT32_MAX))
    if bad.size:
        k = int(bad[0])
        raise UserError(
            f"export: the log's time at row {k + 1} is {float(t[k])!r} s: a ROS 2 stamp holds times from 0 to {INT32_MAX} s "
            f"({bad.size} rows out of range; shift the log's times to start at 0)"
        )
    fault = np.asarray(log.fault)
    bad = np.flatnonzero((fault < -(2**31)) | (fault > INT32_MAX))
    if bad.size:
        k = int(bad[0])
        raise UserError(f"export: the fault at row {k + 1} is {int(fault[k])}, which does not fit an int32 (std_msgs/Int32)")


def _vec(row, idx) -> dict:
    out = {"x": 0.0, "y": 0.0, "z": 0.0}
    for value, i in zip(row, idx, strict=True):
        out["xyz"[i]] = float(value)
    return out


def messages(log: TrialLog, axes=None):
    """``(topic, type, time_ns, message as a dict)`` for every message of the export, in time order."""
    idx = _axes(log, axes)
    zero = {"x": 0.0, "y": 0.0, "z": 0.0}
    t0_ns = 0
    yield "/dsguide/meta", TOPICS["/dsguide/meta"], t0_ns, {"data": json.dumps(log.meta, sort_keys=True)}
    for k in range(len(log)):
        t = float(log.t[k])
        ns = round(t * 1e9)  # checked: 0 <= t < 2**31 s
        header = {"stamp": {"sec": ns // 1_000_000_000, "nanosec": ns % 1_000_000_000}, "frame_id": FRAME}
        for name, field in (("master", "xm"), ("robot", "xr")):
            pose = {"position": _vec(getattr(log, field)[k], idx), "orientation": {"x": 0.0, "y": 0.0, "z": 0.0, "w": 1.0}}
            yield f"/{name}/pose", TOPICS[f"/{name}/pose"], ns, {"header": header, "pose": pose}
        for name, field in (("master", "vm"), ("robot", "vr")):
            twist = {"linear": _vec(getattr(log, field)[k], idx), "angular": dict(zero)}
            yield f"/{name}/twist", TOPICS[f"/{name}/twist"], ns, {"header": header, "twist": twist}
        for topic, field in (("/master/guidance_force", "uc"), ("/master/human_force", "uh")):
            yield (
                topic,
                TOPICS[topic],
                ns,
                {"header": header, "wrench": {"force": _vec(getattr(log, field)[k], idx), "torque": dict(zero)}},
            )
        yield "/guidance/active", TOPICS["/guidance/active"], ns, {"data": bool(log.active[k])}
        for topic, field in (("/guidance/closeness", "closeness"), ("/guidance/k_perp", "k_perp")):
            value = float(getattr(log, field)[k])
            yield topic, TOPICS[topic], ns, {"data": value if math.isfinite(value) else float("nan")}
        yield "/guidance/fault", TOPICS["/guidance/fault"], ns, {"data": int(log.fault[k])}


def _need(module: str):
    try:
        return __import__(module, fromlist=["_"])
    except ImportError as exc:
        raise ImportError(f'export needs {module.split(".")[0]}: pip install "dsguide[ros]" ({exc})') from exc


def export_log(log: TrialLog, out, fmt: str, *, axes=None) -> Path:
    """Write ``log`` as an MCAP file or a rosbag2 folder at ``out``; returns the path.

    Raises
    ------
    ValueError
        For an unknown format, bad axes, or an ``out`` that exists.
    ImportError
        When the ``ros`` extra is not installed.
    """
    if fmt not in FORMATS:
        raise UserError(f"export: unknown format {fmt!r}; expected one of {list(FORMATS)}")
    out = Path(out)
    if out.exists():
        raise UserError(f"export: {out} exists; choose another --out (nothing is replaced)")
    if not out.parent.is_dir():
        raise UserError(f"export: the folder {out.parent} does not exist; create it or choose another --out")
    _axes(log, axes)
    _check_fits(log)
    if fmt == "mcap":
        return _write_mcap(log, out, axes)
    return _write_rosbag2(log, out, axes)


def _write_mcap(log, out: Path, axes) -> Path:
    writer_mod = _need("mcap_ros2.writer")
    tmp = out.with_name(out.name + ".part")
    try:
        with tmp.open("wb") as fh:
            writer = writer_mod.Writer(fh)
            schemas = {name: writer.register_msgdef(name, text) for name, text in MSGDEFS.items()}
            for topic, kind, ns, msg in messages(log, axes):
                writer.write_message(topic, schemas[kind], msg, log_time=ns, publish_time=ns)
            writer.finish()
        tmp.replace(out)
    finally:
        tmp.unlink(missing_ok=True)
    return out


def _write_rosbag2(log, out: Path, axes) -> Path:
    rosbag2 = _need("rosbags.rosbag2")
    typesys = _need("rosbags.typesys")
    store = typesys.get_typestore(typesys.Stores.ROS2_HUMBLE)
    T = store.types

    def build(kind: str, msg: dict):
        if kind == "std_msgs/msg/String":
            return T[kind](data=msg["data"])
        if kind.startswith("std_msgs/"):
            return T[kind](data=msg["data"])
        stamp = T["builtin_interfaces/msg/Time"](sec=msg["header"]["stamp"]["sec"], nanosec=msg["header"]["stamp"]["nanosec"])
        header = T["std_msgs/msg/Header"](stamp=stamp, frame_id=msg["header"]["frame_id"])
        v3 = lambda d: T["geometry_msgs/msg/Vector3"](x=d["x"], y=d["y"], z=d["z"])  # noqa: E731
        if kind.endswith("PoseStamped"):
            p, q = msg["pose"]["position"], msg["pose"]["orientation"]
            pose = T["geometry_msgs/msg/Pose"](
                position=T["geometry_msgs/msg/Point"](x=p["x"], y=p["y"], z=p["z"]),
                orientation=T["geometry_msgs/msg/Quaternion"](x=q["x"], y=q["y"], z=q["z"], w=q["w"]),
            )
            return T[kind](header=header, pose=pose)
        if kind.endswith("TwistStamped"):
            return T[kind](header=header, twist=T["geometry_msgs/msg/Twist"](linear=v3(msg["twist"]["linear"]),
                                                                              angular=v3(msg["twist"]["angular"])))  # fmt: skip
        w = msg["wrench"]
        return T[kind](header=header, wrench=T["geometry_msgs/msg/Wrench"](force=v3(w["force"]), torque=v3(w["torque"])))

    try:
        with rosbag2.Writer(out, version=9) as writer:
            conns = {topic: writer.add_connection(topic, kind, typestore=store) for topic, kind in TOPICS.items()}
            for topic, kind, ns, msg in messages(log, axes):
                writer.write(conns[topic], ns, store.serialize_cdr(build(kind, msg), kind))
    except BaseException:
        shutil.rmtree(out, ignore_errors=True)  # never half a bag on disk
        raise
    return out


def sample_count(log: TrialLog) -> dict[str, int]:
    """How many messages each topic gets (every row on every topic; the meta once)."""
    return {topic: (1 if topic == "/dsguide/meta" else len(log)) for topic in TOPICS}
