"""The named physical hypotheses of the diagnosis, one module each (station.model.extended.Extension).

Each is registered here by one import line; its module documents its equations and parameters.
The order below is the order names appear in a model's name ("linear+arm-dynamics+...").
"""
from __future__ import annotations

from . import (nonlinear_kinematics, arm_dynamics, lateral_friction, viscous_damping,  # noqa: F401
               gyro_scale, accel_scale, time_offset, accel_bias, clock_rate, pendulum_length)
