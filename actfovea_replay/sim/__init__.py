"""MuJoCo tabletop simulator: the robot from OUR URDF, two cameras, a LIBERO-style controller.

Importing this package sets ``MUJOCO_GL=egl`` when it is unset (rendering falls back to OSMesa;
see :mod:`actfovea_replay.sim.render`).

* :class:`SimConfig` - robot, task, seed, image size, control and render settings.
* :class:`TabletopEnv` - ``reset() -> Observation``, ``step(action) -> StepResult``.
* :data:`ROBOTS` / :class:`RobotSpec` - ``panda`` (default) and ``ur5e``.
* :data:`TASKS` - ``reach``, ``pick``, ``pick_place`` with predicates and step limits.
* :func:`renderer_info` - backend and GL vendor/renderer/version strings for logs.
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from actfovea_replay.sim.config import COLOR_PALETTE, TASKS, SimConfig, TaskSpec
from actfovea_replay.sim.env import VIEWS, StepResult, TabletopEnv, TaskObjects
from actfovea_replay.sim.render import gl_backend, renderer_info
from actfovea_replay.sim.robots import ROBOTS, RobotSpec, get_robot

__all__ = [
    "COLOR_PALETTE",
    "ROBOTS",
    "TASKS",
    "VIEWS",
    "RobotSpec",
    "SimConfig",
    "StepResult",
    "TabletopEnv",
    "TaskObjects",
    "TaskSpec",
    "get_robot",
    "gl_backend",
    "renderer_info",
]
