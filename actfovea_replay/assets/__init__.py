"""Data files shipped with the package: robot URDFs in ``robots/``."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path

from actfovea_replay.errors import UsageError

__all__ = ["available_robots", "robot_urdf_path"]


def available_robots() -> tuple[str, ...]:
    """Names of the bundled robots (``panda``, ``ur5e``), sorted."""
    robots = files(__name__).joinpath("robots")
    return tuple(
        sorted(
            entry.name.removesuffix(".urdf")
            for entry in robots.iterdir()
            if entry.name.endswith(".urdf")
        )
    )


def robot_urdf_path(name: str) -> Path:
    """Path of the bundled URDF of robot ``name`` (e.g. ``"panda"``).

    Raises:
        UsageError: no robot of that name is bundled.
    """
    resource = files(__name__).joinpath("robots").joinpath(f"{name}.urdf")
    if not resource.is_file():
        msg = f"no bundled robot '{name}'; bundled robots: {', '.join(available_robots())}"
        raise UsageError(msg)
    return Path(str(resource))
