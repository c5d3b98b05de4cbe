"""The constants of the chunk geometry (:class:`ChunkGeometryConfig`), the config section
``chunk_geometry``, and the default lengths the geometry's functions share with it.

The geometry itself (the path of a chunk, its scores and features) is
:mod:`actfovea_replay.monitor.chunk_geometry`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from actfovea_replay.bounds import check_ceilings
from actfovea_replay.errors import ConfigError

#: Default translational motion dims of the path (x, y, z position deltas).
DEFAULT_MOTION_DIMS = (0, 1, 2)
#: Default minimum path length (in path units, i.e. actions x ``scale``) for direction, lateral
#: and roughness scores; below it they are NaN. 0.02 is 2% of one full-scale unit action.
DEFAULT_MIN_PATH_LENGTH = 0.02
#: Default minimum step length for a step to count in the curvature.
DEFAULT_MIN_STEP_LENGTH = 0.005


def _check(ok: bool, name: str, requirement: str, value: object) -> None:
    if not ok:
        msg = f"chunk_geometry.{name} {requirement}, got {value!r}"
        raise ConfigError(msg)


@dataclass(frozen=True, slots=True, kw_only=True)
class ChunkGeometryConfig:
    """Constants of the chunk geometry. The paper fixes none of them; the defaults are ours.

    Lengths are in path units: actions times the ``scale`` given to :func:`chunk_features`
    (action units by default; for the normalized LIBERO-style actions of our policies one unit
    is one full-scale step).
    """

    # Dims integrated into the path (lateral ratio, curvature, directions, magnitude, roughness):
    # the 3 translational deltas. Rotation deltas are not positions, so they stay out.
    motion_dims: tuple[int, ...] = DEFAULT_MOTION_DIMS
    # Dims compared by the overlap disagreement; None = every dim but the gripper (rotation drift
    # shows there too).
    overlap_dims: tuple[int, ...] | None = None
    # Index of the gripper command (negative counts from the end); never part of any score.
    gripper_dim: int = -1
    # Below this path length (or displacement norm) direction, lateral and roughness scores are
    # NaN rather than noise.
    min_path_length: float = DEFAULT_MIN_PATH_LENGTH
    # Steps shorter than this are dropped from the curvature.
    min_step_length: float = DEFAULT_MIN_STEP_LENGTH
    # Number of leading actions whose summed displacement is the "first-action direction".
    first_steps: int = 1
    # Overlaps shorter than this many steps give NaN overlap scores.
    min_overlap_steps: int = 1
    # Weights of the chunk drift score (lateral / 0.5, endpoint disagreement, curvature / pi).
    drift_lateral_weight: float = 1.0
    drift_endpoint_weight: float = 1.0
    drift_curvature_weight: float = 1.0

    def __post_init__(self) -> None:
        _check(len(self.motion_dims) >= 1, "motion_dims", "must name at least one dim", ())
        for name in ("motion_dims", "overlap_dims"):
            dims = getattr(self, name)
            if dims is None:
                continue
            _check(
                len(set(dims)) == len(dims) and all(isinstance(d, int) for d in dims),
                name,
                "must be distinct integers",
                dims,
            )
            _check(
                self.gripper_dim < 0 or self.gripper_dim not in dims,
                name,
                f"must not contain the gripper dim {self.gripper_dim}",
                dims,
            )
        for name in ("min_path_length", "min_step_length"):
            value = getattr(self, name)
            _check(0.0 <= value < math.inf, name, "must be >= 0 and finite", value)
        _check(self.first_steps >= 1, "first_steps", "must be >= 1", self.first_steps)
        _check(
            self.min_overlap_steps >= 1, "min_overlap_steps", "must be >= 1", self.min_overlap_steps
        )
        weights = (
            self.drift_lateral_weight,
            self.drift_endpoint_weight,
            self.drift_curvature_weight,
        )
        for name, value in zip(
            ("drift_lateral_weight", "drift_endpoint_weight", "drift_curvature_weight"),
            weights,
            strict=True,
        ):
            _check(0.0 <= value < math.inf, name, "must be >= 0 and finite", value)
        _check(sum(weights) > 0.0, "drift_*_weight", "must not all be 0", weights)
        check_ceilings(self, "chunk_geometry")
