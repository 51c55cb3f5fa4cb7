"""The rig's four modes of oscillation from a set of parameter values: eq. (5)'s eigenvalues, named.

The linear model, eq. (3), M q'' + K q = w with q = [sigma tau psi theta], in the state-space form of
eq. (5), x' = F x + G w(x), x = [q, q']::

    F = [ 0       I ]          w  ~  D q'   near rest, D = -(J^T diag(c_X, c_Y) J + diag(0, 0, c_N, c_M))
        [ -M^-1 K 0 ]          (J: the c.g. velocity Jacobian of eq. (4); c_*: the viscous terms)

The eigenvalues of F + G [0 D] come in conjugate pairs lambda = -zeta omega +- i omega sqrt(1 - zeta^2);
each pair is one mode, named by the coordinate that dominates the position part of its eigenvector
(the paper's names): sigma -> longitudinal sway, tau -> lateral sway, psi -> yaw, theta -> pitch.
Longitudinal sway and pitch are always coupled (a double pendulum), and e and Iyz_B couple yaw to both,
so the names are assigned as a one-to-one matching that maximises the summed normalised components
(a mode's position part scaled to unit length), not by each mode's largest component alone.

The quadratic damping law, eq. (4), has zero slope at rest: it contributes no linear damping, so the
damping ratio is that of the viscous terms c_X, c_Y, c_N, c_M only (zero for the paper's model).

Checks (Beaver): without coupling (e = Iyz_B = 0) the yaw mode is the bifilar pendulum's,
omega^2 = g d^2 / (R_o Iz_B / m), and the lateral sway is always omega^2 = g / R_l.
"""
from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from ..rig import Rig
from ..model.contract import batch
from ..model.equations import STATES
from ..model.linear import LinearModel

MODE_NAMES: dict[str, str] = {
    "sigma": "longitudinal sway",
    "tau": "lateral sway",
    "psi": "yaw",
    "theta": "pitch",
}
"""The paper's name of the mode each generalized coordinate of eq. (3) dominates."""


@dataclass(frozen=True)
class Mode:
    """One mode of oscillation of the rig.

    name : "longitudinal sway", "lateral sway", "yaw" or "pitch"
    omega : undamped natural angular frequency |lambda| [rad/s]
    frequency : omega / (2 pi) [Hz]
    damping : damping ratio zeta = -Re(lambda) / |lambda| [-] (viscous terms only; see the module)
    shape : the position part of the eigenvector, |component| per coordinate sigma, tau, psi, theta,
        scaled to unit length [-]
    """

    name: str
    omega: float
    frequency: float
    damping: float
    shape: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)

    @property
    def omega_damped(self) -> float:
        """Damped angular frequency omega sqrt(1 - zeta^2) [rad/s]: where the mode's spectral line sits."""
        return self.omega * float(np.sqrt(max(0.0, 1.0 - self.damping ** 2)))


def rig_modes(values: Mapping[str, float], rig: Rig, model: LinearModel | None = None) -> tuple[Mode, ...]:
    """The rig's four oscillatory modes for parameter values, sorted by frequency.

    values : parameter name -> value, SI (as FitResult.params.values() or a truth's values); names
        it lacks take the model's default values (e.g. a truth without the viscous terms c_*)
    rig : the rig (R_o, d, m)
    model : a variant of the linear family (default: the paper's `linear` model)

    Raises ValueError when F does not have four oscillatory (complex-pair) modes, e.g. for a c.g.
    above the knife edges (r <= 0) or a strongly overdamped viscous law.
    """
    model = model or LinearModel()
    full = model.default_parameters(rig).values()
    full.update({k: float(v) for k, v in values.items()})
    sy = model.system(batch(full), rig)
    F = np.real(sy.F[0]).copy()
    c = np.real(sy.dc[0, 4:])   # viscous c_X, c_Y, c_N, c_M: the law's slope at rest
    J = np.real(sy.jac[0])
    D = -(J.T @ np.diag(c[:2]) @ J + np.diag([0.0, 0.0, c[2], c[3]]))
    F[4:, 4:] += np.real(sy.Minv[0]) @ D
    lam, vec = np.linalg.eig(F)
    upper = np.flatnonzero(lam.imag > 1e-12 * np.abs(lam).max())
    if upper.size != len(STATES):
        raise ValueError(f"rig modes: expected {len(STATES)} oscillatory modes of eq. (5), "
                         f"found {upper.size} (eigenvalues {np.round(lam, 6).tolist()})")
    lam, vec = lam[upper], vec[:, upper]
    shapes = np.abs(vec[:4])
    shapes /= np.linalg.norm(shapes, axis=0)
    from scipy.optimize import linear_sum_assignment   # here: scipy.optimize takes ~0.4 s to import
    rows, cols = linear_sum_assignment(-shapes)    # rows: coordinates, cols: modes
    out = []
    for coord, k in zip(rows, cols):
        om = float(np.abs(lam[k]))
        zeta = float(-lam[k].real / om)
        zeta = 0.0 if abs(zeta) < 1e-12 else zeta   # rounding of an undamped pair, not damping
        out.append(Mode(MODE_NAMES[STATES[coord]], om, om / (2.0 * np.pi), zeta,
                        tuple(float(s) for s in shapes[:, k])))
    return tuple(sorted(out, key=lambda m: m.omega))
