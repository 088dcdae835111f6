"""Remote robots for a trial: the ideal follower (default) or a MuJoCo KUKA LBR iiwa 14.

:func:`make_follower` turns a name (``ideal``, ``mujoco``) into a follower for a scene; the
MuJoCo arm needs the extra ``mujoco`` and is imported only when asked for.
"""

from __future__ import annotations

from .._names import ROBOTS
from ..errors import UserError
from ..scene import Scene
from ..teleop.trial import Follower, IdealFollower

__all__ = ["ROBOTS", "make_follower"]


def make_follower(robot: str | None, scene: Scene) -> Follower:
    """The follower named ``robot`` (``ideal`` or ``mujoco``) for ``scene``.

    Parameters
    ----------
    robot : str or None
        ``None`` or ``"ideal"``: :class:`~dsguide.teleop.IdealFollower`; ``"mujoco"``:
        :class:`~dsguide.robots.mujoco_arm.MujocoArm` (the scene's boxes become its geoms).
    scene : Scene

    Raises
    ------
    ValueError
        For an unknown name.
    ImportError
        For ``mujoco`` without the package (the message says what to install).
    """
    if robot in (None, "ideal"):
        return IdealFollower()
    if robot == "mujoco":
        from .mujoco_arm import MujocoArm

        return MujocoArm(scene)
    raise UserError(f"unknown robot {robot!r}; choose one of {list(ROBOTS)}")
