"""The constants of the action-conditioned foveation, Eqs. 2-3 (:class:`FoveationConfig`).

The config section ``foveation``; the foveation itself (the preserve mask, the background mask
and the foveated image) is :mod:`actfovea_replay.monitor.foveation`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from actfovea_replay.bounds import check_ceilings
from actfovea_replay.errors import ConfigError


def _check(ok: bool, name: str, requirement: str, value: object) -> None:
    if not ok:
        msg = f"foveation.{name} {requirement}, got {value!r}"
        raise ConfigError(msg)


@dataclass(frozen=True, slots=True, kw_only=True)
class FoveationConfig:
    """Every constant of Eqs. 2-3. The paper fixes none of these values; the defaults are ours.

    Radii are fractions of the image's shorter side, so one config serves 128 px and 256 px
    images and other cameras alike (at 128 px the defaults are r_c = 15.4 px, r_Gamma = 7.7 px,
    r_m = 5.1 px).
    """

    # r_c of Eq. 2: radius of the contact disk M_c around c_t (fraction of the shorter side).
    # 0.12 covers the gripper fingers and a grasped object at the sim's camera distances.
    contact_radius: float = 0.12
    # r_Gamma of Eq. 2: half-width of the corridor M_Gamma around the projected polyline Gamma_t
    # (fraction of the shorter side). Half of r_c: the corridor marks where the tcp will pass.
    corridor_radius: float = 0.06
    # r_m of Eq. 2: safety margin of the dilation (fraction of the shorter side); absorbs
    # projection and calibration error of a few pixels.
    margin: float = 0.04
    # EMA rate of the background mask: ema_t = ema_{t-1} + rate * ((1 - M_t) - ema_{t-1}),
    # in (0, 1]; 1 disables smoothing. 0.5: a pixel the fovea leaves fades back into the
    # background over ~3 steps instead of flickering.
    background_ema_rate: float = 0.5
    # Threshold t of the EMA, in [0, 1): soft (default) B-bar = clip((ema - t) / (1 - t), 0, 1);
    # hard B-bar = 1 where ema >= t else 0.
    background_threshold: float = 0.5
    # Use the hard threshold instead of the soft ramp.
    hard_threshold: bool = False
    # alpha of Eq. 3: the bounded edit strength, in [0, 1]. 0.5 keeps half of the original
    # background, so the edit desensitizes rather than erases it.
    alpha: float = 0.5
    # Standard deviation of E's Gaussian smoothing (fraction of the shorter side; 0 disables).
    # 0.02 = 2.6 px at 128 px: removes texture and small high-contrast patterns, keeps layout.
    blur_sigma: float = 0.02
    # Weight of the grayscale in E's colour-grayscale mix, in [0, 1] (0 = colour kept).
    gray_mix: float = 0.5
    # Strength of E's grey-world normalization, in [0, 1]: each channel's gain moves this far
    # from 1 toward (global mean / channel mean); 1 = full grey-world white balance.
    normalization_strength: float = 1.0
    # Bound on each grey-world gain (and its inverse), >= 1, so a dark channel is not blown up.
    max_gain: float = 2.0

    def __post_init__(self) -> None:
        for name in ("contact_radius", "corridor_radius", "margin"):
            value = getattr(self, name)
            _check(0.0 <= value <= 1.0, name, "must be in [0, 1] (fraction of the side)", value)
        rate = self.background_ema_rate
        _check(0.0 < rate <= 1.0, "background_ema_rate", "must be in (0, 1]", rate)
        threshold = self.background_threshold
        _check(0.0 <= threshold < 1.0, "background_threshold", "must be in [0, 1)", threshold)
        _check(0.0 <= self.alpha <= 1.0, "alpha", "must be in [0, 1]", self.alpha)
        _check(0.0 <= self.blur_sigma <= 0.5, "blur_sigma", "must be in [0, 0.5]", self.blur_sigma)
        _check(0.0 <= self.gray_mix <= 1.0, "gray_mix", "must be in [0, 1]", self.gray_mix)
        strength = self.normalization_strength
        _check(0.0 <= strength <= 1.0, "normalization_strength", "must be in [0, 1]", strength)
        _check(
            1.0 <= self.max_gain < math.inf, "max_gain", "must be >= 1 and finite", self.max_gain
        )
        check_ceilings(self, "foveation")

    def radii_px(self, height: int, width: int) -> tuple[float, float, float]:
        """(r_c, r_Gamma, r_m) in pixels for an image of ``height`` x ``width``."""
        side = float(min(height, width))
        return (self.contact_radius * side, self.corridor_radius * side, self.margin * side)
