"""Residual analysis: what the simulation gets wrong, channel by channel, from a fit's residuals.

The paper verifies its model "by a residual analysis": residuals that are larger than the measurement
resolution, or that do not show the expected noisy character, point to errors in the model or bias in
the estimates; second-order nonlinearities show up as lines at combinations of the mode frequencies.
Per channel (p, q, r [rad/s], ax, ay, az [m/s^2]) this module gives

  level       RMS of the residual beside the channel's resolution, and their ratio;
  whiteness   the normalised autocorrelation of the sample sequence and the Ljung-Box portmanteau test
                  rho(k) = sum_i (x_i - xbar)(x_{i+k} - xbar) / sum_i (x_i - xbar)^2,   k = 1..K
                  Q = N (N + 2) sum_{k <= L} rho(k)^2 / (N - k)  ~  chi^2(L - fitted) for white noise,
              with the 95 % band +-1.96 / sqrt(N) of each rho(k) and the fraction of lags outside it
              (L = min(10, N // 5) keeps the test's level honest; K = min(50, N // 4) lags are shown);
  spectrum    the Hann-tapered periodogram at the actual sample times, and its significant lines,
              found one at a time and removed (prewhitening) so that no line is counted twice;
  location    each line against the mode frequencies (station.diagnosis.modes): a mode, a harmonic
              (2, 3 x a mode), a sum or difference of two modes, or unexplained.

Samples may be irregular (real logs: ~31 Hz with gaps). The whiteness test treats the finite samples
as a sequence, whatever their spacing; the periodogram is a Fourier sum at the actual times (no
resampling: interpolating white noise would colour it and bias the white-noise floor):

    P(f) = |sum_i w_i (x_i - xw) exp(-2 pi i f t_i)|^2 / sum_i w_i^2,      w_i = Hann taper of t_i

(xw the taper-weighted mean), normalised so that white noise of variance s^2 has E P(f) = s^2 at
every frequency [unit^2]. The grid is f_k = k / T, T = N dt with dt the median interval (on a
uniform grid: the FFT's bins, and the FFT computes it), from k = 2 (bins 0 and 1 carry the removed
mean through the taper's main lobe) to below the median interval's Nyquist frequency 1 / (2 dt).

Significance. For white Gaussian noise each ordinate is exponential, P(P(f) > x E P) = exp(-x); the
floor E P is estimated as median(P) / ln 2 (robust to the lines themselves, unlike the variance
spread over the band), and a line is significant when its ordinate exceeds x = ln(n_freqs / alpha)
times the floor: by Bonferroni, with the floor known, the probability that any of the n_freqs tested
ordinates of white noise does is at most alpha. Neighbouring Hann bins are correlated (fewer
independent frequencies than bins: lower), the floor is estimated (higher); measured at nominal
0.025: 2.8 % of 6000 uniform 600-sample channels, 2.8 % of 1800 irregular ones.

`analyse` splits its alpha equally between the Ljung-Box test and the line search, so a channel of
white Gaussian residuals is called not white with probability about alpha (measured: 5.1 % at
alpha = 0.05 and 0.98 % at 0.01 over 6000 uniform channels; 4.8 % and 1.2 % over 1800 irregular).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from ..constants import MIN_SAMPLES
from ..estimation.result import FitResult
from ..rig import Rig
from ..series import CHANNEL_UNITS, CHANNELS
from . import chi2
from .modes import Mode, rig_modes

DEFAULT_ALPHA = 0.05
"""Default false-alarm probability of a channel's verdict `white` for white Gaussian residuals [-]."""
Q_LAGS = 10
"""Most lags in the Ljung-Box statistic: L = min(Q_LAGS, N // 5) [samples] (Hyndman's rule for
non-seasonal series). Q's variance grows beyond chi^2's 2 L as L / N grows: at N = 600, white Gaussian
noise, nominal level 0.025, L = 10 rejects 2.6 %, L = 20 2.8 %, L = 50 3.6 % (20000 sequences)."""
ACF_LAGS = 50
"""Most lags of the autocorrelation shown beside the test: min(ACF_LAGS, N // 4) [samples]; at 20
samples/s they span 2.5 s, a third of the Beaver's slowest (yaw) period."""
RMS_LIMIT = 2.0
"""Default RMS / resolution above which a channel's residual is "above resolution" [-]: the simulated
noise of one resolution plus quantisation gives sqrt(1 + 1/12) = 1.04."""
MAX_PEAKS = 8
"""Default number of lines the spectrum search removes before it stops."""
TOLERANCE_BINS = 1.0
"""Default tolerance of a line's location, in frequency bins 1 / T: the Rayleigh resolution, the
closest two lines of a record of length T can be told apart."""
FIRST_BIN = 2
"""Lowest frequency bin tested: bins 0 and 1 carry the removed mean through the Hann main lobe."""
BLOCK = 64
"""Frequencies per block of the direct Fourier sum (memory BLOCK x N complex)."""
REFINE_STEPS = 17
"""Trial frequencies across +-1 bin before a line's frequency is refined by Brent's search."""
MERGE_BINS = 2.0
"""A line found within this many bins of a reported one is the same line's remainder (a decaying
swing's lines are broader than one bin): it is removed but not reported again."""

Modes = Sequence[Mode] | Sequence[tuple[str, float]]
"""Mode frequencies: Mode objects (station.diagnosis.modes) or (name, omega [rad/s]) pairs."""


# --------------------------------------------------------------------------- results

@dataclass(frozen=True)
class Whiteness:
    """The autocorrelation of a residual sequence and the Ljung-Box test of whiteness.

    lags : (K,) lags k = 1..K shown, K = min(ACF_LAGS, N // 4), at least the test's L [samples]
    rho : (K,) normalised autocorrelation rho(k) (mean removed) [-]
    band : half-width of the two-sided 95 % band of rho(k) for white noise, 1.96 / sqrt(N) [-]
    fraction_outside : fraction of the K lags with |rho(k)| > band [-] (about 0.05 for white noise)
    q_lags : L, the lags 1..L in the statistic (default_lags) [samples]
    q : Ljung-Box statistic Q = N (N + 2) sum_{k <= L} rho(k)^2 / (N - k) [-]
    dof : degrees of freedom of its chi-square distribution, L - fitted
    p_value : P(chi^2(dof) > Q) [-]
    alpha : the test's level [-]: white when p_value >= alpha
    n : number of samples N in the sequence
    """

    lags: np.ndarray
    rho: np.ndarray
    band: float
    fraction_outside: float
    q_lags: int
    q: float
    dof: int
    p_value: float
    alpha: float
    n: int

    @property
    def white(self) -> bool:
        """Whether the Ljung-Box test accepts whiteness at level alpha."""
        return bool(self.p_value >= self.alpha)


@dataclass(frozen=True)
class Location:
    """Where a spectral line sits among the mode frequencies.

    label : e.g. "yaw", "2 x yaw", "pitch + longitudinal sway", "longitudinal sway - yaw", or
        "unexplained" when no candidate lies within the tolerance
    kind : "mode", "harmonic", "sum", "difference" or "unexplained"
    nearest : label of the nearest candidate (also when unexplained); "" if there are no modes
    omega : the nearest candidate's angular frequency [rad/s]; NaN if there are no modes
    offset : the line's angular frequency minus the nearest candidate's [rad/s]
    tolerance : the largest |offset| that still explains the line [rad/s]
    alternatives : labels of the other candidates within the tolerance, nearest first (the Beaver's
        two sway modes, for one, are 0.004 Hz apart: no 30 s record tells them apart)
    """

    label: str
    kind: str
    nearest: str
    omega: float
    offset: float
    tolerance: float
    alternatives: tuple[str, ...] = ()


@dataclass(frozen=True)
class Peak:
    """A significant line in a residual's spectrum.

    frequency : the line's frequency, refined between the grid's bins [Hz]
    omega : 2 pi frequency [rad/s]
    power_ratio : the tested ordinate over the white-noise floor [-] (above the threshold)
    p_value : Bonferroni-corrected false-alarm probability min(1, n_freqs exp(-power_ratio)) [-]
    amplitude : amplitude of the sinusoid fitted by least squares at `frequency` [channel unit:
        rad/s or m/s^2]
    location : where it sits among the mode frequencies
    """

    frequency: float
    omega: float
    power_ratio: float
    p_value: float
    amplitude: float
    location: Location


@dataclass(frozen=True)
class Spectrum:
    """The residual's tapered periodogram and its significant lines.

    frequency : (K,) tested frequencies f_k = k / T, k = FIRST_BIN.. below Nyquist [Hz]
    power : (K,) periodogram ordinates of the residual (before any line was removed) [unit^2];
        white noise of variance s^2 has mean ordinate s^2
    floor : white-noise floor median(power) / ln 2 [unit^2]
    threshold : significance factor ln(n_freqs / alpha) over the floor [-]
    bin : frequency spacing 1 / T [Hz], T = (t_N - t_1) + dt, dt the median sample interval [s]
    alpha : false-alarm probability of the whole search [-]
    uniform : whether the samples are uniformly spaced (to 1e-6 of dt)
    peaks : the significant lines in the order found, each the strongest of what was left
    """

    frequency: np.ndarray
    power: np.ndarray
    floor: float
    threshold: float
    bin: float
    alpha: float
    uniform: bool
    peaks: tuple[Peak, ...]

    @property
    def n_freqs(self) -> int:
        """Number of frequencies tested."""
        return int(self.frequency.size)


@dataclass(frozen=True)
class ChannelResiduals:
    """One channel's residual analysis.

    channel : "p", "q", "r" [rad/s], "ax", "ay", "az" [m/s^2];  unit : its unit
    present : whether the channel has any finite residual (absent channels are all NaN)
    n : number of finite samples
    rms : RMS of the finite residuals [unit] (NaN when absent);  mean : their mean [unit]
    resolution : the channel's resolution [unit];  rms_ratio : rms / resolution [-]
    rms_limit : rms_ratio above which the residual is "above resolution" [-]
    whiteness, spectrum : None when absent or shorter than MIN_SAMPLES samples
    """

    channel: str
    unit: str
    present: bool
    n: int
    rms: float
    mean: float
    resolution: float
    rms_ratio: float
    rms_limit: float
    whiteness: Whiteness | None
    spectrum: Spectrum | None

    @property
    def peaks(self) -> tuple[Peak, ...]:
        """The significant spectral lines (none when absent)."""
        return () if self.spectrum is None else self.spectrum.peaks

    @property
    def white(self) -> bool:
        """Residuals with the noisy character of white noise: Ljung-Box accepts and no significant line."""
        return self.whiteness is not None and self.whiteness.white and not self.peaks

    @property
    def at_noise_level(self) -> bool:
        """Residual RMS within rms_limit times the channel's resolution."""
        return self.present and bool(self.rms_ratio <= self.rms_limit)


@dataclass(frozen=True)
class Finding:
    """One thing the residuals say the model gets wrong.

    channel : the channel's name
    kind : "not white", "above resolution", "peak" or "too short"
    text : one line for people, e.g. "peak at 0.278 Hz near 2 x yaw (amplitude 2e-05 rad/s, ...)"
    peak : the line, for kind "peak"; else None
    """

    channel: str
    kind: str
    text: str
    peak: Peak | None = None


@dataclass(frozen=True)
class ResidualReport:
    """The residual analysis of every channel.

    channels : one ChannelResiduals per channel, in the input's order
    findings : what the residuals say the model gets wrong (empty when every channel is white and at
        the noise level)
    modes : the (name, omega [rad/s]) the lines were located against
    alpha : false-alarm probability of each channel's verdict `white` [-]
    """

    channels: tuple[ChannelResiduals, ...]
    findings: tuple[Finding, ...]
    modes: tuple[tuple[str, float], ...]
    alpha: float

    def __getitem__(self, channel: str) -> ChannelResiduals:
        for c in self.channels:
            if c.channel == channel:
                return c
        names = ", ".join(c.channel for c in self.channels)
        raise KeyError(f"no channel {channel!r} (expected one of: {names})")

    @property
    def present(self) -> tuple[str, ...]:
        """Names of the channels with residuals."""
        return tuple(c.channel for c in self.channels if c.present)

    @property
    def white(self) -> bool:
        """Every present channel white (and at least one present)."""
        return bool(self.present) and all(c.white for c in self.channels if c.present)

    @property
    def at_noise_level(self) -> bool:
        """Every present channel white and within its RMS limit: nothing for the model to explain."""
        return self.white and all(c.at_noise_level for c in self.channels if c.present)


# --------------------------------------------------------------------------- whiteness

def default_lags(n: int) -> int:
    """The Ljung-Box statistic's number of lags L = min(Q_LAGS, n // 5), at least 1, for n samples.

    A model error is a line at a mode frequency (periods of 3 to 7 s, 60 to 140 samples at 20/s) or a
    slowly coloured sequence: either keeps rho(k) near its lag-1 value over the first lags, so a short
    L loses little power, and it keeps Q's chi-square law, hence the test's level, honest (Q_LAGS).
    """
    return max(1, min(Q_LAGS, n // 5))


def autocorrelation(x: np.ndarray, lags: int) -> np.ndarray:
    """Normalised autocorrelation rho(k), k = 1..lags [-], of a sequence x (mean removed; NaNs dropped)."""
    x = np.asarray(x, dtype=float)
    x = x[np.isfinite(x)]
    x = x - x.mean()
    n = x.size
    if lags >= n:
        raise ValueError(f"autocorrelation: expected fewer lags than the {n} samples, found {lags}")
    nfft = 1 << int(np.ceil(np.log2(2 * n)))
    spec = np.fft.rfft(x, nfft)
    acov = np.fft.irfft(spec * np.conj(spec), nfft)[:lags + 1]
    if acov[0] <= 0.0:
        return np.zeros(lags)
    return acov[1:] / acov[0]


def whiteness(x: np.ndarray, lags: int | None = None, alpha: float = DEFAULT_ALPHA,
              fitted: int = 0) -> Whiteness:
    """The Ljung-Box test of whiteness of the finite samples of x, taken as a sequence.

    x : (N,) residuals [unit]; NaNs are dropped and the rest taken in order (irregular or gapped
        sample times are treated as a sequence: lag k is k samples, whatever their spacing)
    lags : L, the number of lags in Q (default: default_lags(N))
    alpha : the test's level [-]
    fitted : parameters fitted to the residual sequence itself, subtracted from the chi-square's
        degrees of freedom (L - fitted). Ljung and Box subtract the p + q coefficients of an ARMA model
        fitted to the series; an output-error fit's parameters shape a deterministic trajectory, not
        the residuals' autocorrelation, so the default is 0.
    """
    x = np.asarray(x, dtype=float)
    n = int(np.isfinite(x).sum())
    L = default_lags(n) if lags is None else int(lags)
    if not 0 <= fitted < L < n:
        raise ValueError(f"whiteness: expected 0 <= fitted < lags < N = {n}, found fitted = {fitted}, "
                         f"lags = {L}")
    shown = max(L, min(ACF_LAGS, n // 4))
    rho = autocorrelation(x, shown)
    k = np.arange(1, shown + 1)
    q = float(n * (n + 2) * np.sum(rho[:L] ** 2 / (n - k[:L])))
    dof = L - int(fitted)
    band = 1.96 / np.sqrt(n)
    return Whiteness(_frozen(k), _frozen(rho), float(band), float(np.mean(np.abs(rho) > band)), L, q, dof,
                     chi2.sf(q, dof), float(alpha), n)


# --------------------------------------------------------------------------- spectrum

class _Periodogram:
    """The tapered periodogram at fixed sample times t (N,) [s]: grid, taper and Fourier kernel.

    Uniform samples take the FFT (the grid f_k = k / T is its bins); others the direct sum, in blocks
    of frequencies: one block of exp(-2 pi i j bin t) and each block's phase exp(-2 pi i f_k0 t) give
    every frequency, so memory stays N (BLOCK + K / BLOCK) however long the record. `direct` forces
    the direct sum (a test compares the two).
    """

    def __init__(self, t: np.ndarray, direct: bool = False):
        self.t = t
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        if not dt > 0.0:
            raise ValueError("spectrum: expected increasing sample times, found a median interval of "
                             f"{dt} s")
        self.uniform = bool(np.all(np.abs(np.diff(t) - dt) <= 1e-6 * dt))
        self.span = float(t[-1] - t[0] + dt)
        self.bin = 1.0 / self.span
        k_nyquist = int(np.floor(self.span / (2.0 * dt) + 1e-9))
        self.freq = np.arange(FIRST_BIN, k_nyquist) * self.bin
        self.tc = t - 0.5 * (t[0] + t[-1])   # centred: a well-conditioned least-squares fit
        self.w = 0.5 * (1.0 - np.cos(2.0 * np.pi * (t - t[0] + 0.5 * dt) / self.span))
        self.w2 = float(np.sum(self.w ** 2))
        self.fft = self.uniform and not direct
        if not self.fft:
            nb = min(BLOCK, self.freq.size)
            self.block = np.exp(-2j * np.pi * np.outer(np.arange(nb) * self.bin, self.tc))
            self.phase = np.exp(-2j * np.pi * np.outer(self.tc, self.freq[::nb]))

    def _taper(self, x: np.ndarray) -> np.ndarray:
        return self.w * (x - np.sum(self.w * x) / np.sum(self.w))

    def power(self, x: np.ndarray) -> np.ndarray:
        """P(f_k) on the grid [unit^2]."""
        y = self._taper(x)
        if self.fft:
            z = np.fft.rfft(y)[FIRST_BIN:FIRST_BIN + self.freq.size]
        else:   # z[j, b] at f = f_{b BLOCK} + j bin
            z = (self.block @ (self.phase * y[:, None])).ravel(order="F")[:self.freq.size]
        return np.abs(z) ** 2 / self.w2

    def sinusoid(self, f: float, x: np.ndarray) -> tuple[float, np.ndarray, float]:
        """Least squares a cos + b sin + c at f [Hz] on the actual times: amplitude hypot(a, b) [unit],
        the fit (N,) [unit] and the sum of squares it explains [unit^2]."""
        ph = 2.0 * np.pi * f * self.tc
        basis = (np.cos(ph), np.sin(ph), np.ones_like(ph))
        gram = np.array([[np.sum(u * v) for v in basis] for u in basis])
        rhs = np.array([np.sum(u * x) for u in basis])
        coef = np.linalg.solve(gram, rhs)
        return (float(np.hypot(coef[0], coef[1])), coef[0] * basis[0] + coef[1] * basis[1] + coef[2],
                float(coef @ rhs))

    def refine(self, f0: float, x: np.ndarray) -> float:
        """The least-squares (for one sinusoid in white noise, maximum-likelihood) frequency [Hz] within
        a bin of the grid frequency f0 [Hz]: the best of REFINE_STEPS steps, then Brent's search."""
        from scipy.optimize import minimize_scalar   # here: scipy.optimize takes ~0.4 s to import
        explained = lambda f: -self.sinusoid(f, x)[2]   # noqa: E731
        steps = f0 + np.linspace(-1.0, 1.0, REFINE_STEPS) * self.bin
        best = steps[int(np.argmin([explained(f) for f in steps]))]
        h = 2.0 * self.bin / (REFINE_STEPS - 1)
        found = minimize_scalar(explained, bounds=(best - h, best + h), method="bounded",
                                options={"xatol": 1e-5 * self.bin})
        return float(found.x) if found.fun <= explained(best) else float(best)


def spectrum(t: np.ndarray, x: np.ndarray, alpha: float = DEFAULT_ALPHA, modes: Modes | None = None,
             max_peaks: int = MAX_PEAKS, tolerance_bins: float = TOLERANCE_BINS) -> Spectrum:
    """The residual's tapered periodogram and its significant lines, located among the modes.

    t : (N,) sample times [s], increasing, uniform or not;  x : (N,) residuals [unit], NaNs dropped
    alpha : false-alarm probability of the whole search for white Gaussian noise [-]
    modes : mode frequencies to locate the lines against (none: every line is "unexplained")
    max_peaks : most lines removed before the search stops
    tolerance_bins : a line's location tolerance, in bins 1 / T

    The search: compute P on the grid, take its largest ordinate; if it exceeds ln(n_freqs / alpha)
    times the floor median(P) / ln 2, refine its frequency within a bin to the sinusoid that fits
    what is left best by least squares (the taper serves detection; the untapered fit is the better
    estimator: its scatter is within 10 % of the Cramer-Rao bound), subtract that sinusoid and repeat.
    Only the first test decides whether white noise shows a line, so the search's false-alarm
    probability is that of one Bonferroni-corrected test: about alpha (module docstring).
    """
    t = np.asarray(t, dtype=float)
    x = np.asarray(x, dtype=float)
    keep = np.isfinite(x) & np.isfinite(t)
    return _spectrum(_Periodogram(t[keep]), x[keep], alpha, _mode_pairs(modes), max_peaks, tolerance_bins)


def _spectrum(pg: _Periodogram, x: np.ndarray, alpha: float, modes: tuple[tuple[str, float], ...],
              max_peaks: int, tolerance_bins: float) -> Spectrum:
    n_freqs = pg.freq.size
    if n_freqs < 2:
        raise ValueError(f"spectrum: expected a record of several bins, found {n_freqs} frequencies")
    threshold = float(np.log(n_freqs / alpha))
    tolerance = 2.0 * np.pi * pg.bin * tolerance_bins
    cands = candidates(modes)
    power0 = pg.power(x)
    floor0 = float(np.median(power0) / np.log(2.0))
    rest = x.copy()
    power, floor = power0, floor0
    peaks: list[Peak] = []
    for _ in range(max_peaks):
        k = int(np.argmax(power))
        if not power[k] > 0.0:      # an identically zero residual has no lines
            break
        ratio = float(power[k] / floor) if floor > 0.0 else np.inf
        if not ratio > threshold:
            break
        f = pg.refine(float(pg.freq[k]), rest)
        amplitude, fitted, _ = pg.sinusoid(f, rest)
        rest = rest - fitted
        if all(abs(f - p.frequency) > MERGE_BINS * pg.bin for p in peaks):
            om = 2.0 * np.pi * f
            peaks.append(Peak(f, om, ratio, float(min(1.0, n_freqs * np.exp(-ratio))), amplitude,
                              _locate(om, cands, tolerance)))
        power = pg.power(rest)
        floor = float(np.median(power) / np.log(2.0))
    return Spectrum(_frozen(pg.freq), _frozen(power0), floor0, threshold, pg.bin, float(alpha), pg.uniform,
                    tuple(peaks))


# --------------------------------------------------------------------------- location

def candidates(modes: Modes | None) -> tuple[tuple[str, str, float], ...]:
    """Every frequency a line may be explained by: (label, kind, omega [rad/s]).

    Each mode ("yaw"), its harmonics ("2 x yaw", "3 x yaw"), and for each pair the sum ("pitch +
    longitudinal sway", lower first) and difference ("longitudinal sway - pitch", higher first); the
    sum of a mode with itself is its second harmonic.
    """
    ms = sorted(_mode_pairs(modes), key=lambda m: m[1])
    out = [(name, "mode", om) for name, om in ms]
    out += [(f"{h} x {name}", "harmonic", h * om) for h in (2, 3) for name, om in ms]
    for i, (a, wa) in enumerate(ms):
        for b, wb in ms[i + 1:]:
            out.append((f"{a} + {b}", "sum", wa + wb))
            out.append((f"{b} - {a}", "difference", wb - wa))
    return tuple(out)


def locate(omega: float, modes: Modes | None, tolerance: float) -> Location:
    """Where a line at omega [rad/s] sits among the modes' frequencies, within tolerance [rad/s]."""
    return _locate(float(omega), candidates(modes), float(tolerance))


def _locate(omega: float, cands: tuple[tuple[str, str, float], ...], tolerance: float) -> Location:
    if not cands:
        return Location("unexplained", "unexplained", "", float("nan"), float("nan"), tolerance)
    off = np.array([omega - c[2] for c in cands])
    order = np.argsort(np.abs(off), kind="stable")
    label, kind, om = cands[order[0]]
    nearest = float(off[order[0]])
    if abs(nearest) > tolerance:
        return Location("unexplained", "unexplained", label, om, nearest, tolerance)
    alt = tuple(cands[i][0] for i in order[1:] if abs(off[i]) <= tolerance)
    return Location(label, kind, label, om, nearest, tolerance, alt)


# --------------------------------------------------------------------------- the report

def analyse(t: np.ndarray, residuals: np.ndarray, resolution: Sequence[float], modes: Modes | None = None,
            alpha: float = DEFAULT_ALPHA, channels: Sequence[str] = CHANNELS, lags: int | None = None,
            fitted: int = 0, rms_limit: float = RMS_LIMIT, max_peaks: int = MAX_PEAKS,
            tolerance_bins: float = TOLERANCE_BINS) -> ResidualReport:
    """The residual analysis of every channel: level, whiteness, spectral lines and where they sit.

    t : (N,) sample times [s], increasing, uniform or irregular
    residuals : (N, C) measured minus model, columns `channels` [rad/s, m/s^2]; NaN where absent
    resolution : (C,) each channel's resolution [rad/s, m/s^2] (Rig.resolution)
    modes : mode frequencies to locate lines against (rig_modes(...), or (name, omega [rad/s]) pairs)
    alpha : false-alarm probability of each channel's verdict `white` for white Gaussian residuals
        [-], split equally: the Ljung-Box test at alpha / 2 and the line search at alpha / 2
    channels : the columns' names (default p q r ax ay az)
    lags, fitted : the whiteness test's lags and degrees-of-freedom reduction (see `whiteness`)
    rms_limit : RMS / resolution above which a channel is "above resolution" [-]
    max_peaks, tolerance_bins : see `spectrum`
    """
    t = np.asarray(t, dtype=float)
    res = np.asarray(residuals, dtype=float)
    resolution = np.asarray(resolution, dtype=float)
    channels = tuple(channels)
    if t.ndim != 1 or res.shape != (t.size, len(channels)) or resolution.shape != (len(channels),):
        raise ValueError(f"analyse: expected t (N,), residuals (N, {len(channels)}) and resolution "
                         f"({len(channels)},), found {t.shape}, {res.shape} and {resolution.shape}")
    pairs = _mode_pairs(modes)
    kernels: dict[bytes, _Periodogram] = {}
    out = []
    for i, name in enumerate(channels):
        keep = np.isfinite(res[:, i]) & np.isfinite(t)
        x, n = res[keep, i], int(keep.sum())
        rms = float(np.sqrt(np.mean(x ** 2))) if n else float("nan")
        mean = float(np.mean(x)) if n else float("nan")
        wh = sp = None
        if n >= MIN_SAMPLES:
            wh = whiteness(x, lags, alpha / 2.0, fitted)
            key = keep.tobytes()
            if key not in kernels:   # channels sampled alike share the Fourier kernel
                kernels[key] = _Periodogram(t[keep])
            sp = _spectrum(kernels[key], x, alpha / 2.0, pairs, max_peaks, tolerance_bins)
        ratio = rms / float(resolution[i]) if resolution[i] > 0 else float("nan")
        out.append(ChannelResiduals(name, CHANNEL_UNITS.get(name, ""), n > 0, n, rms, mean,
                                    float(resolution[i]), ratio, float(rms_limit), wh, sp))
    return ResidualReport(tuple(out), tuple(f for c in out for f in _findings(c)), pairs, float(alpha))


def analyse_fit(result: FitResult, rig: Rig, alpha: float = DEFAULT_ALPHA, **options) -> ResidualReport:
    """`analyse` of a FitResult's residuals, the lines located among the fitted rig's modes.

    result : a station.estimation.FitResult (t [s], residuals (N, 6), params)
    rig : the rig it was fitted with (resolution, and R_o, d, m for the modes)
    options : passed on to `analyse` (lags, fitted, rms_limit, max_peaks, tolerance_bins)
    """
    modes = rig_modes(result.params.values(), rig)
    return analyse(result.t, result.residuals, rig.resolution, modes, alpha, result.channels, **options)


def _findings(c: ChannelResiduals) -> list[Finding]:
    if not c.present:
        return []
    if c.whiteness is None:
        return [Finding(c.channel, "too short", f"too short to analyse ({c.n} samples, "
                                                f"at least {MIN_SAMPLES} needed)")]
    out = []
    if not c.at_noise_level:
        out.append(Finding(c.channel, "above resolution",
                           f"above resolution (RMS {c.rms:.3g} {c.unit}, {c.rms_ratio:.3g} x the "
                           f"resolution {c.resolution:.3g} {c.unit})"))
    w = c.whiteness
    if not w.white:
        out.append(Finding(c.channel, "not white",
                           f"not white (Ljung-Box Q = {w.q:.4g} over {w.dof} degrees of freedom, "
                           f"p = {w.p_value:.2g}; {w.fraction_outside:.0%} of lags outside the 95 % band)"))
    for p in c.peaks:
        where = (", unexplained" if p.location.kind == "unexplained" else f" near {p.location.label}")
        alt = p.location.alternatives
        also = f"; also within tolerance: {', '.join(alt)}" if alt else ""
        out.append(Finding(c.channel, "peak",
                           f"peak at {p.frequency:.4g} Hz{where} (amplitude {p.amplitude:.3g} {c.unit}, "
                           f"{p.power_ratio:.3g} x the noise floor, p = {p.p_value:.2g}{also})", p))
    return out


def _mode_pairs(modes: Modes | None) -> tuple[tuple[str, float], ...]:
    if not modes:
        return ()
    return tuple((m.name, float(m.omega)) if isinstance(m, Mode) else (str(m[0]), float(m[1])) for m in modes)


def _frozen(a: np.ndarray) -> np.ndarray:
    a = np.array(a)
    a.setflags(write=False)
    return a
