"""Time series of IMU samples: the array form every part of the station exchanges.

Channels, always in this order, in the measurement frame F_M:
    p, q, r      body rotation rates [rad/s]
    ax, ay, az   specific forces [m/s^2]
A channel that was not measured is all NaN (gyro-only logs have NaN accelerometer columns).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

CHANNELS: tuple[str, ...] = ("p", "q", "r", "ax", "ay", "az")
CHANNEL_UNITS: dict[str, str] = {
    "p": "rad/s", "q": "rad/s", "r": "rad/s",
    "ax": "m/s^2", "ay": "m/s^2", "az": "m/s^2",
}


@dataclass(frozen=True)
class ImuSeries:
    """IMU samples as arrays.

    t : (N,) time at which the physical signal occurred [s] (the anti-aliasing filter delay removed)
    y : (N, 6) measurements in F_M, columns CHANNELS [rad/s, m/s^2]; NaN where a channel is absent
    t_acq : (N,) acquisition time as the device stamped it [s] (t = t_acq - filter_delay)
    """

    t: np.ndarray
    y: np.ndarray
    t_acq: np.ndarray | None = None
    meta: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float)
        y = np.asarray(self.y, dtype=float)
        if t.ndim != 1 or y.shape != (t.size, len(CHANNELS)):
            raise ValueError(f"ImuSeries: expected t (N,) and y (N, 6), found {t.shape} and {y.shape}")
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "y", y)
        if self.t_acq is not None:
            object.__setattr__(self, "t_acq", np.asarray(self.t_acq, dtype=float))

    @property
    def present(self) -> tuple[str, ...]:
        """Names of channels that hold at least one finite sample."""
        return tuple(c for i, c in enumerate(CHANNELS) if np.isfinite(self.y[:, i]).any())

    def window(self, t_from: float | None = None, t_to: float | None = None) -> "ImuSeries":
        """Samples with t_from <= t <= t_to [s], on this series' own time axis."""
        keep = np.ones(self.t.size, dtype=bool)
        if t_from is not None:
            keep &= self.t >= t_from
        if t_to is not None:
            keep &= self.t <= t_to
        t_acq = None if self.t_acq is None else self.t_acq[keep]
        return ImuSeries(self.t[keep], self.y[keep], t_acq, dict(self.meta))

    def __len__(self) -> int:
        return int(self.t.size)
