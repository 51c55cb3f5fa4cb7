"""Start values from the rig file and the data alone: the user never supplies an initial state.

1. Measured rates and specific forces are rotated into F_B by the rig file's nominal IMU orientation.
2. Mode frequencies come from the spectra (Hann window, zero padding, parabolic peak interpolation):
   the yaw mode from r_B, the pitch mode from q_B and the longitudinal sway from Ax_B (q_B's second
   peak in gyro-only data), the lateral sway from Ay_B; a pair or peak is kept only where it gives a
   plausible geometry (0 < r < R_o, R_o/4 < R_l < 4 R_o), since a short window's leakage can pose
   as a mode.
3. Inverting the mode frequencies of eq. (3) with e = Iyz = 0:
     yaw:            omega_psi^2 = g d^2 / (R_o Iz/m)
     lateral sway:   omega_tau^2 = g / R_l
     sway and pitch: omega_1^2 omega_2^2 = g^2 r / (R_o k),
                     omega_1^2 + omega_2^2 = g (k + r^2 + r R_o) / (R_o k),   k = Iy/m
   so r = g S / P - g^2 / (R_o P) - R_o and k = g^2 r / (R_o P) with S, P the sum and product.
4. The IMU orientation correction from the mean specific force (gravity's direction in F_M).
5. The initial state and rate biases by linear least squares (outputs are linear in them when the
   damping is zero), weighted by the channels' resolutions.
"""
from __future__ import annotations

import numpy as np

from .. import frames
from ..constants import G0
from ..errors import DataError
from ..model import Variant
from ..model.equations import DAMPING, INITIAL_STATE
from ..model.propagate import Grid
from ..params import FREE, ParameterSet
from ..rig import Rig
from ..series import ImuSeries


def uniform(t: np.ndarray, y: np.ndarray, dt: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Resample (t, y) linearly onto a uniform grid of step dt [s] (default: the median interval)."""
    dt = float(np.median(np.diff(t))) if dt is None else dt
    tu = np.arange(t[0], t[-1] + 1e-12, dt)
    return tu, np.interp(tu, t, y)


def spectral_peaks(t: np.ndarray, y: np.ndarray, n_peaks: int = 2, f_min: float = 0.02,
                   f_max: float | None = None, dt: float | None = None) -> list[tuple[float, float]]:
    """The strongest spectral peaks of y(t): [(angular frequency [rad/s], power)], strongest first.

    dt : the step [s] to resample to (default: t's median interval; callers with several channels
    of one t pass it once)"""
    return spectral_peaks_rows(t, np.asarray(y)[None], (n_peaks,), f_min, f_max, dt)[0]


def spectral_peaks_rows(t: np.ndarray, ys: np.ndarray, n_peaks, f_min: float = 0.02,
                        f_max: float | None = None, dt: float | None = None) -> list[list[tuple[float, float]]]:
    """`spectral_peaks` of each row of ys (k, N) at once (one transform for every row; each row's
    result that of its own call), n_peaks[i] peaks of row i."""
    if len(ys) == 0:
        return []
    dt = float(np.median(np.diff(t))) if dt is None else dt
    resampled = [uniform(t, y, dt) for y in ys]
    tu = resampled[0][0]
    yu = np.array([y for _, y in resampled])
    yu = yu - np.mean(yu, axis=1)[:, None]
    dt = tu[1] - tu[0]
    n = tu.size
    nfft = 1 << int(np.ceil(np.log2(n * 4)))  # 4x zero padding; the peak is then interpolated
    specs = np.abs(np.fft.rfft(yu * np.hanning(n), nfft, axis=1)) ** 2
    f = np.fft.rfftfreq(nfft, dt)
    f_max = f_max if f_max is not None else 0.4 / dt
    ok = (f >= f_min) & (f <= f_max)
    # keep peaks separated by more than the Hann window's main-lobe half-width (2 bins of the record),
    # strongest first (a stable order: equal powers by frequency)
    lobe = 2 * np.pi * 2.0 / (n * dt)
    out = []
    for row, spec, want in zip(yu, specs, n_peaks):
        kept: list[tuple[float, float]] = []
        out.append(kept)
        if np.all(np.abs(row) <= 1e-8):   # np.allclose(yu, 0), NaN included, without its overhead
            continue
        loc = np.where(ok[1:-1] & (spec[1:-1] > spec[:-2]) & (spec[1:-1] >= spec[2:]))[0] + 1
        la, lb, lc = (np.log(spec[loc + k] + 1e-300) for k in (-1, 0, 1))
        den = la - 2 * lb + lc
        off = np.where(den != 0, 0.5 * (la - lc) / np.where(den != 0, den, 1.0), 0.0)
        omega = 2 * np.pi * (f[loc] + off * (f[1] - f[0]))
        power = spec[loc]
        for i in np.argsort(-power, kind="stable"):
            w = float(omega[i])
            if all(abs(w - k[0]) > lobe for k in kept):
                kept.append((w, float(power[i])))
            if len(kept) == want:
                break
    return out


def inertia_from_frequencies(rig: Rig, series: ImuSeries) -> dict[str, float]:
    """r, Iy_B, Iz_B, R_l start values from the mode frequencies (see the module docstring)."""
    R_o, d, m = rig.pendulum_length, rig.half_separation, rig.mass
    c_nom = frames.dcm_from_euler(*np.radians(rig.imu_orientation_deg))
    y = np.where(np.isfinite(series.y), series.y, 0.0)
    omega_b = y[:, :3] @ c_nom  # C_MB^T omega_M, row-wise
    f_b = y[:, 3:] @ c_nom
    t = series.t
    dt = float(np.median(np.diff(t)))
    out: dict[str, float] = {}
    have_acc = np.isfinite(series.y[:, 3:]).any()
    # the four spectra at once: r_B (yaw), q_B (pitch), and where measured Ay_B (lateral), Ax_B
    rows = [omega_b[:, 2], omega_b[:, 1]] + ([f_b[:, 1], f_b[:, 0]] if have_acc else [])
    yaw, pitch, lat, sway = (spectral_peaks_rows(t, np.array(rows), (1, 3, 3, 4), dt=dt) + [[], []])[:4]
    w_psi = yaw[0][0] if yaw else np.sqrt(G0 / R_o) * d / R_o * 2
    out["Iz_B"] = m * G0 * d ** 2 / (R_o * w_psi ** 2)
    # the lateral sway: an Ay_B peak away from the yaw's, for an effective length near the arms'
    lat = [G0 / p[0] ** 2 for p in lat if abs(p[0] - w_psi) > 0.1 * w_psi]
    lat = [R_l for R_l in lat if 0.25 * R_o < R_l < 4 * R_o]
    out["R_l"] = lat[0] if lat else R_o
    # the sway-pitch pair: the pitch mode is the strongest peak of q_B; the longitudinal sway, which
    # barely moves q_B, is the strongest peak of Ax_B (where it dominates) away from the pitch and yaw
    # peaks, else q_B's next peak. A pair is kept only if it gives a plausible 0 < r < R_o: a short
    # window's spectral leakage can pose as a mode.
    r, k = 0.2 * R_o, None
    if pitch:
        w_pitch = pitch[0][0]
        cands = [p[0] for p in sway]
        cands += [p[0] for p in pitch[1:] if p[1] > 1e-4 * pitch[0][1]]
        for w2 in cands:
            if abs(w2 - w_pitch) < 0.1 * w_pitch or abs(w2 - w_psi) < 0.1 * w_psi:
                continue
            S, P = w_pitch ** 2 + w2 ** 2, (w_pitch * w2) ** 2
            r_try = G0 * S / P - G0 ** 2 / (R_o * P) - R_o
            if 0 < r_try < R_o:
                r, k = r_try, G0 ** 2 * r_try / (R_o * P)
                break
    if k is None and pitch:
        # one mode seen: take it as the pitch mode of the double pendulum with r = 0.2 R_o
        w2_ = pitch[0][0] ** 2
        # omega^4 R_o^2 k - omega^2 g R_o (k + r^2 + r R_o) + g^2 R_o r = 0, linear in k
        den = w2_ ** 2 * R_o ** 2 - w2_ * G0 * R_o
        k = (w2_ * G0 * R_o * (r ** 2 + r * R_o) - G0 ** 2 * R_o * r) / den if den != 0 else None
        if k is not None and k <= 0:
            k = None
    out["r"] = r
    out["Iy_B"] = m * (k if k is not None else 0.6 * out["Iz_B"] / m)
    return out


def orientation_from_gravity(rig: Rig, series: ImuSeries) -> dict[str, float]:
    """rho_x_M, rho_y_M correcting the nominal orientation so that gravity points as measured."""
    acc = series.y[:, 3:]
    if not np.isfinite(acc).all(axis=0).all():
        return {}
    c_nom = frames.dcm_from_euler(*np.radians(rig.imu_orientation_deg))
    u = c_nom @ np.array([0.0, 0.0, -G0])
    mvec = np.mean(acc, axis=0)
    mvec = mvec / np.linalg.norm(mvec) * G0
    rho = -np.cross(u, mvec) / G0 ** 2
    return {"rho_x_M": float(rho[0]), "rho_y_M": float(rho[1]), "rho_z_M": float(rho[2])}


def initial_state_lsq(model: Variant, params: ParameterSet, series: ImuSeries, rig: Rig,
                      grid: Grid | None = None) -> dict[str, float]:
    """Initial state and free rate biases by weighted linear least squares, damping set to zero.

    Returns values (not corrections): a rate bias started away from zero, as in a refit from a
    previous fit's estimates, comes back as the bias the data give."""
    names = list(INITIAL_STATE)
    vals = params.values()
    for n in DAMPING:
        vals[n] = 0.0
    for n in names:
        vals[n] = 0.0
    bias_names = [f"bias_{c}" for c in ("p", "q", "r")
                  if f"bias_{c}" in params and params[f"bias_{c}"].status == FREE]
    # at rest and without damping the outputs are linear in the initial state and the biases:
    # the sensitivities are the least-squares columns
    w = 1.0 / np.asarray(rig.resolution)
    mask = np.isfinite(series.y)
    meas = np.where(mask, series.y, 0.0)
    # the weighted columns A (6N, k) and right-hand side b (6N,) straight into the normal equations,
    # a block of samples at a time (no copy of S over the record): a gyro channel's products are
    # summed; an acceleration channel compares dynamic parts only (its DC holds gravity and the
    # excluded biases), so its columns and right-hand side are centred on their means, by the
    # co-moments of [S; rhs] merged block by block (Chan et al.'s pairwise update: no cancellation)
    k = len(names) + len(bias_names)
    AtA = np.zeros((k, k))
    Atb = np.zeros(k)
    count = np.zeros(6)
    mean = np.zeros((6, k + 1))
    comoment = np.zeros((6, k + 1, k + 1))
    start_model = model.start_model()
    closed = start_model.free_response(vals, series.t, rig, grid)
    if closed is not None:
        # the linear model's closed form (C Phi^n, one record-long block), the rate biases' unit columns
        y_free, S_free = closed
        S_units = np.zeros((len(bias_names),) + y_free.shape)
        for i, n in enumerate(bias_names):
            S_units[i, :, "pqr".index(n[-1])] = 1.0
        blocks = [(0, series.t.size, y_free, np.concatenate([S_free, S_units]))]
    else:
        blocks = start_model.sensitivity_blocks(vals, names + bias_names, series.t, rig, grid)
    for a, b, y0, S in blocks:
        m = mask[a:b]
        # [S; rhs] channel first (6, k + 1, present and absent), the absent samples zeroed out of every sum
        Z = np.empty((6, k + 1, b - a))
        Z[:, :k] = np.moveaxis(S, 2, 0)
        Z[:, k] = (meas[a:b] - y0).T
        Z *= m.T[:, None, :]
        nb = m.sum(axis=0)
        G = np.matmul(Z[:3], Z[:3].transpose(0, 2, 1)) * (w[:3] ** 2)[:, None, None]   # the gyros
        AtA += G[:, :k, :k].sum(axis=0)
        Atb += G[:, :k, k].sum(axis=0)
        for c in range(3, 6):
            if nb[c] == 0:
                continue
            mu = Z[c].sum(axis=1) / nb[c]
            D = (Z[c] - mu[:, None]) * m[:, c]
            delta = mu - mean[c]
            tot = count[c] + nb[c]
            comoment[c] += D @ D.T + np.outer(delta, delta) * (count[c] * nb[c] / tot)
            mean[c] += delta * (nb[c] / tot)
            count[c] = tot
    for c in range(3, 6):
        C = comoment[c] * w[c] ** 2
        AtA += C[:k, :k]
        Atb += C[:k, k]
    # column-scaled normal equations, solved by the SVD of the small (k x k) matrix
    scale = np.sqrt(np.diag(AtA))
    scale[scale == 0] = 1.0
    sol = (np.linalg.pinv(AtA / np.outer(scale, scale), rcond=1e-12, hermitian=True) @ (Atb / scale)) / scale
    # the initial state was set to zero, so its solution is the value; the biases kept their start
    # values in y0, so their solution is a correction to that start
    start = np.array([0.0] * len(names) + [vals[n] for n in bias_names])
    return dict(zip(names + bias_names, map(float, start + sol)))


MAX_SWING_ANGLE = 0.8
"""[rad] (46 deg) a gyro whose amplitude over its frequency implies a larger swing angle is not
measuring a bifilar swing in rad/s (the station's real logs reach 0.4 rad, a Beaver push 0.03)."""


def check_swing(rig: Rig, series: ImuSeries) -> None:
    """Raise DataError when the rates never rise above the noise (there is no swing to fit), or
    imply a swing far too large for a pendulum rig (rates logged in deg/s, declared rad/s)."""
    rates = series.y[:, :3]
    ok = np.isfinite(rates).any(axis=0)
    if not ok.any():
        return
    spread = np.nanmax(rates[:, ok], axis=0) - np.nanmin(rates[:, ok], axis=0)
    res = np.asarray(rig.resolution[:3])[ok]
    if np.all(spread < 50 * res):
        raise DataError(f"no swing found: the rates vary by at most {spread.max():.3g} rad/s, "
                        f"within 50 resolutions ({res.max():.3g} rad/s) of rest; give the aircraft a push")
    # the angle each gyro's swing implies: its amplitude over its dominant frequency
    whole = float(np.median(np.diff(series.t)))
    channels = np.flatnonzero(ok)
    complete = [j for j in channels if np.isfinite(rates[:, j]).all()]   # one transform for these
    spectra = dict(zip(complete, spectral_peaks_rows(series.t, rates[:, complete].T, (1,) * len(complete), dt=whole)))
    for j in channels:
        x = rates[:, j]
        good = np.isfinite(x)
        peaks = spectra[j] if j in spectra else spectral_peaks(series.t[good], x[good], 1)
        if not peaks:
            continue
        amp = 0.5 * (np.max(x[good]) - np.min(x[good]))
        angle = amp / peaks[0][0]
        if angle > MAX_SWING_ANGLE:
            ch = "pqr"[j]
            raise DataError(f"the {ch} rates imply a swing of {np.degrees(angle):.0f} deg at "
                            f"{peaks[0][0] / (2 * np.pi):.3g} Hz, beyond any bifilar swing "
                            f"({np.degrees(MAX_SWING_ANGLE):.0f} deg): were they logged in deg/s "
                            f"but declared rad/s? (station import --map {ch}=COLUMN:deg/s)")


def start_parameters(model: Variant, rig: Rig, series: ImuSeries, grid: Grid | None = None,
                     params: ParameterSet | None = None) -> ParameterSet:
    """The full start parameter set of `model` for this swing, from the rig file and the data."""
    check_swing(rig, series)
    base = params if params is not None else model.default_parameters(rig)
    start = inertia_from_frequencies(rig, series)
    start.update(orientation_from_gravity(rig, series))
    start = {k: v for k, v in start.items() if k in base and base[k].status == FREE}
    ps = base.with_values(start)
    return ps.with_values(initial_state_lsq(model, ps, series, rig, grid))
