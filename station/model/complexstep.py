"""sin, cos, sqrt, tanh, asin and atan for the compiled kernels, to first order in a complex step.

Complex-step derivatives (station.model.contract) carry an imaginary part of ~1e-30 of the real
one. There, f(a + ib) = f(a) + i b f'(a) + O(b^2) holds to the last bit: numba's complex sin is
sin(a) cosh(b) + i cos(a) sinh(b), and for |b| < 1e-8 cosh(b) rounds to 1 and sinh(b) to b, so the
first-order form is the same number, at two real transcendentals instead of four. The generated
exact kinematics (station.model.generated_exact) make 32 such calls a state: two kinematics passes
of 10 and the dependent coordinates' 12; the default model's 30 s fit went from 287 to 266 ms in
bench/fit_speed.py, bit for bit. Larger imaginary parts take that formula in full (sin, cos) or
numba's complex function (sqrt, also off the positive real axis), so these are right for any
argument. asin and atan (the dependent coordinate phi, twice a state) take their first-order
forms, asin(a) + i b / sqrt(1 - a^2) and atan(a) + i b / (1 + a^2), where the neglected second
order is below the last bit (|b| < 1e-8 (1 - |a|) and |b| < 1e-8), at one real transcendental
each instead of numba's complex logarithms and roots: within a unit or two in the last place of
numba's complex functions, not bit for bit. tanh (the lateral hinges' friction, four times a
member a step) takes tanh(a) + i b / cosh(a)^2, at two real transcendentals instead of four: its
real part is the real tanh's, its imaginary part the derivative to 2 units in the last place,
where numba's complex tanh loses the digits of cosh^2 - sinh^2 (6e-14 relative at |a| = 4).
Real arguments go to numpy's real functions: one text serves both number types.
"""
from __future__ import annotations

import numba
import numpy as np
from numba import types
from numba.extending import overload

SMALL_IMAG = 1e-8
"""|Im z| below which sin and cos take the first-order form (cosh, sinh round to 1, Im z) [-]."""

SMALL_RATIO = 1e-10
"""|Im z| / Re z below which sqrt takes the first-order form [-]."""


def csin(z):
    """sin(z) (see the module docstring)."""
    return np.sin(z)


def ccos(z):
    """cos(z) (see the module docstring)."""
    return np.cos(z)


def csqrt(z):
    """sqrt(z) (see the module docstring)."""
    return np.sqrt(z)


def ctanh(z):
    """tanh(z) (see the module docstring)."""
    return np.tanh(z)


def casin(z):
    """asin(z) (see the module docstring)."""
    return np.arcsin(z)


def catan(z):
    """atan(z) (see the module docstring)."""
    return np.arctan(z)


@numba.njit(cache=True)
def _sin_cos_cosh_sinh(z):
    """sin, cos of Re z and cosh, sinh of Im z, the latter as double rounds them for |Im z| <
    SMALL_IMAG (1 and Im z): numba's sin(z) = sin(a) cosh(b) + i cos(a) sinh(b), cos(z) = cos(a)
    cosh(b) - i sin(a) sinh(b) from these, at two transcendentals for a complex step."""
    a, b = z.real, z.imag
    if abs(b) < SMALL_IMAG:
        return np.sin(a), np.cos(a), 1.0, b
    return np.sin(a), np.cos(a), np.cosh(b), np.sinh(b)


@overload(csin)
def _csin(z):
    if isinstance(z, types.Complex):
        def impl(z):
            s, c, ch, sh = _sin_cos_cosh_sinh(z)
            return complex(s * ch, c * sh)
        return impl
    return lambda z: np.sin(z)


@overload(ccos)
def _ccos(z):
    if isinstance(z, types.Complex):
        def impl(z):
            s, c, ch, sh = _sin_cos_cosh_sinh(z)
            return complex(c * ch, -s * sh)
        return impl
    return lambda z: np.cos(z)


@overload(csqrt)
def _csqrt(z):
    if isinstance(z, types.Complex):
        def impl(z):
            a, b = z.real, z.imag
            if a > 0.0 and abs(b) < SMALL_RATIO * a:
                s = np.sqrt(a)
                return complex(s, b / (2.0 * s))
            return np.sqrt(z)
        return impl
    return lambda z: np.sqrt(z)


@overload(casin)
def _casin(z):
    if isinstance(z, types.Complex):
        def impl(z):
            a, b = z.real, z.imag
            if abs(a) < 1.0 and abs(b) < SMALL_IMAG * (1.0 - abs(a)):
                return complex(np.arcsin(a), b / np.sqrt((1.0 - a) * (1.0 + a)))
            return np.arcsin(z)
        return impl
    return lambda z: np.arcsin(z)


@overload(catan)
def _catan(z):
    if isinstance(z, types.Complex):
        def impl(z):
            a, b = z.real, z.imag
            if abs(b) < SMALL_IMAG:
                return complex(np.arctan(a), b / (1.0 + a * a))
            return np.arctan(z)
        return impl
    return lambda z: np.arctan(z)


@overload(ctanh)
def _ctanh(z):
    if isinstance(z, types.Complex):
        def impl(z):
            a, b = z.real, z.imag
            if abs(b) < SMALL_IMAG:
                c = np.cosh(a)   # inf beyond |a| ~ 710: the derivative's 0, as it is to the last bit
                return complex(np.tanh(a), b / (c * c))
            return np.tanh(z)
        return impl
    return lambda z: np.tanh(z)
