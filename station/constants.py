"""Physical constants and the names every part of the station shares, defined once."""
from __future__ import annotations

G0 = 9.80665
"""Standard gravity [m/s^2]."""

INERTIA: tuple[str, ...] = ("r", "e", "Iy_B", "Iz_B", "Iyz_B")
"""The inertia characteristics a swing determines: c.g. depth r [m] and lateral offset e [m] from O,
and the moments and product of inertia about the c.g. in F_B [kg m^2]."""

MIN_SAMPLES = 20
"""Fewest samples a record (an import, or a swing to fit) may hold."""

MIN_IMPORT_SECONDS = 2.0
"""[s] shortest span an imported log may cover (it may hold several swings, or a part of one)."""

MIN_FIT_SECONDS = 5.0
"""[s] shortest swing the estimator takes: several swing periods are needed (the Beaver's yaw period
is 7 s)."""

COACH_TARGET_SIGMA = 0.1
"""[%] the swing coach's default target of every relative sigma (a 30 s Beaver swing at 20 Hz
reaches ~0.04 %): station.diagnosis.coach.TARGET_SIGMA, here so that the command line's options
name it without importing the coach (and with it the estimator and scipy.stats)."""
