"""The scripted mouse of the browser tests and of ``docs/make_screenshots.py``: a press moved through robot-frame points."""

from __future__ import annotations

import time

import numpy as np

STEP_M = 0.004
"""The pointer moves in steps of this length in the robot frame [m] (a mouse reports small moves)."""


def press_along(page, points, speed: float = 0.3) -> None:
    """Press on the first of ``points`` (robot frame [m]) and move through the others at ``speed`` [m/s],
    the button still down (the caller releases it: ``page.mouse.up()``)."""
    points = np.asarray(points, dtype=float)
    xy = page.evaluate("(ps) => ps.map(p => window.dsguide.toScreen(p))", points.tolist())
    page.mouse.move(*xy[0])
    page.mouse.down()
    for k in range(1, len(points)):
        steps = max(1, int(np.linalg.norm(points[k] - points[k - 1]) / STEP_M))
        for j in range(1, steps + 1):
            a = j / steps
            page.mouse.move(xy[k - 1][0] + a * (xy[k][0] - xy[k - 1][0]), xy[k - 1][1] + a * (xy[k][1] - xy[k - 1][1]))
            time.sleep(STEP_M / speed)
