"""station.estimation.solver: the coloured-residual bounds, the SVD's dropped directions, bounds
clipping and the Levenberg-Marquardt fallback of the modified Gauss-Newton iterations."""
from __future__ import annotations

import functools
import threading
from dataclasses import replace

import numpy as np
import pytest
from scipy import stats

import station.estimation.solver as solver
from station.errors import FitError
from station.estimation import FitOptions, Problem, fit
from station.estimation.start import start_parameters
from station.io.presets import load_preset, preset_truth
from station.model import VARIANTS, get_variant
from station.model.contract import batch
from station.model.linear import LinearModel
from station.params import Parameter, ParameterSet
from station.series import ImuSeries
from station.simulation import truth_parameters

INERTIA = ("r", "e", "Iy_B", "Iz_B", "Iyz_B")


def rms_band(n: int) -> np.ndarray:
    """Two-sided 99.9 % band of RMS(z) over n independent z ~ N(0, 1): n RMS^2 ~ chi^2(n)."""
    return np.sqrt(stats.chi2.ppf([0.0005, 0.9995], n) / n)


# --- coloured residuals ---------------------------------------------------------------------------

@functools.lru_cache(maxsize=1)
def noise_free_beaver():
    """(rig, truth, t, y): the estimator's own model of the Beaver swing, 30 s at 20 samples/s, no
    filter, no noise, no quantisation, so that the only error in a fit is the noise added to it."""
    rig = load_preset("beaver")
    truth = preset_truth("beaver")
    t = np.arange(600) / 20.0
    y = np.real(get_variant("linear").outputs(batch(truth_parameters(rig, truth).values()), t, rig)[0])
    return rig, truth, t, y


def ar1(rng: np.random.Generator, shape: tuple[int, int], phi: float) -> np.ndarray:
    """Unit-variance stationary AR(1) noise x_k = phi x_(k-1) + sqrt(1 - phi^2) w_k along axis 0."""
    w = rng.standard_normal(shape)
    x = np.empty(shape)
    x[0] = w[0]
    for k in range(1, shape[0]):
        x[k] = phi * x[k - 1] + np.sqrt(1.0 - phi ** 2) * w[k]
    return x


NOISE = 0.3
"""Noise std in resolutions: small enough that e stays well away from zero (|e| > 5 corrected
sigma), where the linearised bounds hold. At one resolution of this coloured noise e lands within
3 sigma of zero in about 1 seed in 10, and Iz_B then misses by up to 16 corrected sigma: the
nonlinearity that WeakLinearisation reports, not a failure of the colour correction."""


def noisy_fits(phi: float, seeds: range):
    """z = error/sigma and error/sigma_corrected of the inertia parameters (seeds x 5), and every free
    parameter's sigma_corrected/sigma, for fits of the model outputs plus AR(1) noise of NOISE
    resolutions per channel."""
    rig, truth, t, y = noise_free_beaver()
    res = np.asarray(rig.resolution)
    z, zc, ratio = [], [], []
    for seed in seeds:
        r = fit(ImuSeries(t, y + NOISE * res * ar1(np.random.default_rng(seed), y.shape, phi)), rig)
        assert r.converged, (seed, r.reason)
        err = {n: r.params[n].value - truth.values[n] for n in INERTIA}
        z.append([err[n] / r.sigma[n] for n in INERTIA])
        zc.append([err[n] / r.sigma_corrected[n] for n in INERTIA])
        ratio += [r.sigma_corrected[n] / r.sigma[n] for n in r.sigma]
    return np.array(z), np.array(zc), np.array(ratio)


def pooled_rms(z: np.ndarray) -> float:
    return float(np.sqrt(np.mean(z ** 2)))


def test_coloured_noise_makes_the_cramer_rao_bound_optimistic_and_the_correction_honest():
    """Measurement noise with a correlation time of 5 samples (AR(1), phi = exp(-1/5) = 0.82, NOISE
    resolutions per channel) on the model's own outputs, 40 seeds.

    Acceptance: the pooled RMS of z over the 5 inertia parameters and n = 40 seeds against the
    two-sided 99.9 % band of honest bounds, sqrt(chi2.ppf([0.0005, 0.9995], n) / n) = [0.65, 1.38].
    A seed's 5 z are correlated (r~Iy_B, e~Iz_B), but E[z^2] = 1 for each, so the pooled mean square
    still has mean 1 and a variance no larger than that of one z^2 per seed: the chi^2(n) band of
    one parameter is a conservative band for the pool.
    - Cramer-Rao: the swing's modes (0.14-0.5 Hz) sit where this noise's spectrum is 6 to 10 times
      its white level, so the bound is 2.5 to 3 times too small: RMS z far above the band
      (measured 3.16; median sigma_corrected / sigma 2.59).
    - Corrected: inside the band (measured 1.20; per parameter 1.05-1.44, Iyz_B the largest). It
      sits above 1 by construction: the lag window (Bartlett weights up to L = 4 x the first lag
      under 2/sqrt(N), L ~ 50 of N = 600 here) cuts and tapers the autocorrelation (~5 % on
      sigma), and the residual autocorrelation is biased low by what the fit takes out of the noise
      (the biases take its mean: ~(2L + 1)/N of the low-frequency power, ~9 % on sigma).
    """
    n = 40
    z, zc, ratio = noisy_fits(np.exp(-1.0 / 5.0), range(n))
    band = rms_band(n)
    assert pooled_rms(z) > band[1], pooled_rms(z)
    assert band[0] <= pooled_rms(zc) <= band[1], (pooled_rms(zc), band)
    assert np.median(ratio) > 2.0, np.median(ratio)


def test_white_noise_leaves_the_corrected_bound_nearly_unchanged():
    """White noise (phi = 0), same amplitude, 15 seeds: sigma_corrected / sigma stays near 1.

    The residual autocorrelation of white noise at lags 1..L is sampling noise of sd 1/sqrt(N) =
    0.04 (N = 600); with L = 4 (the usual window here) the Bartlett-weighted sum moves the variance
    by sd ~0.09 per channel, sigma by ~0.045: median within 5 % of 1 (measured 0.98), every ratio
    within [0.75, 1.33] (measured 0.83-1.16 over 26 parameters x 15 seeds), and both bounds honest
    (pooled RMS z in the 99.9 % band [0.46, 1.63], as in the coloured test; measured 1.02, 1.06).
    """
    n = 15
    z, zc, ratio = noisy_fits(0.0, range(n))
    assert 0.95 <= np.median(ratio) <= 1.05, np.median(ratio)
    assert 0.75 <= ratio.min() and ratio.max() <= 1.33, (ratio.min(), ratio.max())
    band = rms_band(n)
    for zz in (z, zc):
        assert band[0] <= pooled_rms(zz) <= band[1], (pooled_rms(zz), band)


# --- dropped directions ---------------------------------------------------------------------------

class TwinBias(LinearModel):
    """The linear model with a second r-gyro bias, bias_r_twin, added to bias_r: the two are
    exactly indistinguishable (identical sensitivities), only their sum is determined."""

    name = "test-twin-bias"

    def default_parameters(self, rig):
        ps = super().default_parameters(rig)
        return ParameterSet([*ps, Parameter("bias_r_twin", 0.0, "rad/s", description="duplicates bias_r")])

    @staticmethod
    def _merged(values):
        v = dict(values)
        v["bias_r"] = v["bias_r"] + v.pop("bias_r_twin")
        return v

    def outputs(self, values, t, rig, grid=None):
        return super().outputs(self._merged(values), t, rig, grid)

    def sensitivities(self, values, free, t, rig, grid=None):
        inner = [n for n in free if n != "bias_r_twin"]
        if "bias_r_twin" in free and "bias_r" not in inner:
            inner.append("bias_r")
        y0, S = super().sensitivities(self._merged(values), inner, t, rig, grid)
        return y0, np.stack([S[inner.index("bias_r" if n == "bias_r_twin" else n)] for n in free])


def test_indistinguishable_parameters_are_reported_as_a_dropped_combination(beaver, monkeypatch):
    """Two free parameters with the same effect: the SVD drops their difference, reports it by name
    with its (zero) singular value, and the fit converges to the fit without the duplicate."""
    monkeypatch.setitem(VARIANTS, TwinBias.name, TwinBias)
    rig, truth, series = beaver
    res = fit(series, rig, model=TwinBias.name)
    plain = fit(series, rig)
    assert res.converged, res.reason

    (dropped,) = res.identifiability.dropped
    assert dropped.singular_value < FitOptions().svd_threshold
    (a, ca), (b, cb) = dropped.leading(k=3, floor=1e-6)
    assert {a, b} == {"bias_r", "bias_r_twin"}
    assert ca == pytest.approx(-cb, abs=1e-9) and abs(ca) == pytest.approx(2 ** -0.5, abs=1e-9)
    assert not plain.identifiability.dropped

    # what the data determine is estimated as without the duplicate: the sum, and everything else
    both = res.params["bias_r"].value + res.params["bias_r_twin"].value
    assert abs(both - plain.params["bias_r"].value) < 1e-3 * plain.sigma["bias_r"]
    for n in INERTIA + ("R_l", "x_M", "z_M"):
        assert abs(res.params[n].value - plain.params[n].value) < 1e-3 * plain.sigma[n], n
        assert res.sigma[n] == pytest.approx(plain.sigma[n], rel=1e-6), n


# --- bounds and the line search -------------------------------------------------------------------

class StepSpy:
    """Wraps solver._steps to record every candidate step it offers, one list per iteration."""

    def __init__(self, monkeypatch):
        self.offered: list[list[np.ndarray]] = []
        real = solver._steps

        def spy(dec, g):
            cands: list[np.ndarray] = []
            self.offered.append(cands)
            for cand in real(dec, g):
                cands.append(np.array(cand, copy=True))
                yield cand

        monkeypatch.setattr(solver, "_steps", spy)

    def accepted(self, res, ps: ParameterSet) -> list[int]:
        """The candidate each accepted iteration took (0: full Gauss-Newton, 1: half, 2+: LM): the
        one whose clipped step reproduces the next iterate exactly."""
        free = list(res.history[0].values)
        lo, hi = (np.array([ps[n].bounds[i] for n in free]) for i in (0, 1))
        taken = []
        for i in range(len(res.history) - 1):
            old = np.array([res.history[i].values[n] for n in free])
            new = np.array([res.history[i + 1].values[n] for n in free])
            match = [k for k, c in enumerate(self.offered[i]) if np.array_equal(np.clip(old + c, lo, hi), new)]
            assert len(match) == 1, (i, match)
            taken.append(match[0])
        return taken

    def full_step(self, res, i: int) -> dict[str, float]:
        """Iterate i plus the full Gauss-Newton step offered there, unclipped, by name."""
        free = list(res.history[0].values)
        return {n: res.history[i].values[n] + self.offered[i][0][k] for k, n in enumerate(free)}


def assert_within_bounds(res, ps: ParameterSet) -> None:
    for i, it in enumerate(res.history):
        for n, x in it.values.items():
            lo, hi = ps[n].bounds
            assert lo <= x <= hi, (i, n, x, (lo, hi))


def test_an_iterate_never_leaves_a_parameter_s_bounds(beaver, monkeypatch):
    """Iyz_B bounded to [26, inf) kg m^2, started at 26.5; its estimate is 25.4 +- 0.15 without the
    bound, so the first full Gauss-Newton step crosses 26: clipped there, the iterates stay on or
    inside the bound and the fit converges on it."""
    rig, truth, series = beaver
    spy = StepSpy(monkeypatch)
    start = start_parameters(get_variant("linear"), rig, series)
    ps = ParameterSet(replace(p, value=26.5, bounds=(26.0, np.inf)) if p.name == "Iyz_B" else p for p in start)
    res = fit(series, rig, params=ps)
    assert spy.full_step(res, 0)["Iyz_B"] < 26.0
    assert_within_bounds(res, ps)
    assert res.history[1].values["Iyz_B"] == 26.0
    assert res.converged and res.params["Iyz_B"].value == 26.0


def test_levenberg_marquardt_steps_rescue_a_start_far_from_the_optimum(beaver, monkeypatch):
    """Iy_B started at a fifth of the truth (the pitch mode about sqrt(5) times too fast): the full
    and half Gauss-Newton steps increase the cost, a Levenberg-Marquardt step is taken, and the fit
    reaches the optimum found from the usual start values. On the way a full step would take Iy_B
    below its bound 0: no iterate does."""
    rig, truth, series = beaver
    ref = fit(series, rig)
    spy = StepSpy(monkeypatch)
    mdl = get_variant("linear")
    ps = start_parameters(mdl, rig, series).with_values({"Iy_B": 0.2 * truth.values["Iy_B"]})
    res = fit(series, rig, params=ps)
    taken = spy.accepted(res, ps)
    assert taken[0] >= 2, taken

    # the rejected candidates of the first iteration, evaluated independently of the solver
    prob = Problem(mdl, series, rig)
    j0 = res.history[0].cost
    for cand in spy.offered[0][:2]:
        vals = ps.values()
        vals.update({n: np.clip(x + c, *ps[n].bounds)
                     for (n, x), c in zip(res.history[0].values.items(), cand)})
        try:
            y, _ = prob.evaluate(vals, [], sens=False)
        except FitError:  # a diverged response is rejected too
            continue
        assert prob.cost(prob.residuals(y)) >= j0

    assert res.converged, res.reason
    assert res.history[-1].cost == pytest.approx(ref.history[-1].cost, abs=1e-3)  # [nats]
    for n in INERTIA:
        assert abs(res.params[n].value - ref.params[n].value) < 0.01 * ref.sigma[n], n
    for n in ("r", "Iy_B", "Iz_B"):
        assert abs(res.params[n].value - truth.values[n]) < 3.0 * res.sigma[n], n
    assert any(spy.full_step(res, i)["Iy_B"] < 0.0 for i in range(len(taken)))
    assert_within_bounds(res, ps)


# --- held directions ------------------------------------------------------------------------------

def test_a_held_direction_constrains_every_step_and_the_covariance(beaver):
    """solver._decompose with held constraints c (here two: e alone, and a mix of r and Iy_B): every
    candidate step dp satisfies c^T dp = 0, the pseudo-inverse (the covariance) is annihilated by
    c, and without constraints the decomposition is the plain one, bit for bit."""
    from station.estimation.problem import information
    rig, truth, series = beaver
    mdl = get_variant("linear")
    prob = Problem(mdl, series, rig)
    ps = start_parameters(mdl, rig, series, prob.grid)
    free = ps.free_names()
    y, S = prob.evaluate(ps, free)
    v = prob.residuals(y)
    Mi, g = information(S, v, prob.noise_var(v), prob.mask)
    C = np.zeros((len(free), 2))
    C[free.index("e"), 0] = 1.0
    C[free.index("r"), 1], C[free.index("Iy_B"), 1] = 3.0, -1e-3
    dec = solver._decompose(Mi, FitOptions().svd_threshold, C)
    assert dec[1].shape == (len(free), len(free) - 2) and dec[3].shape == (len(free) - 2, len(free))
    for cand in solver._steps(dec, g):
        # zero to rounding on the scale of the whole step (a lone component that should be 0 comes
        # out exactly 0 with some BLAS kernels and ~1e-18 with others)
        scale = np.abs(C).T @ np.abs(cand) + np.linalg.norm(C, axis=0) * np.linalg.norm(cand)
        assert np.all(np.abs(C.T @ cand) <= 1e-12 * scale)
    cov, dropped = solver.pseudo_inverse(dec, free)
    scale = np.abs(C).T @ np.abs(cov) + np.outer(np.linalg.norm(C, axis=0), np.linalg.norm(cov, axis=0))
    assert np.all(np.abs(C.T @ cov) <= 1e-12 * scale)
    assert dropped == ()
    plain = solver._decompose(Mi, FitOptions().svd_threshold)
    for a, b in zip(plain, solver._decompose(Mi, FitOptions().svd_threshold, np.zeros((len(free), 0)))):
        assert np.array_equal(a, b)


def test_the_linearity_probe_is_one_for_a_quadratic_cost():
    """solver._probe on a cost that is exactly the quadratic model of J (lambda = 1 along every
    direction: none is held) and on one with a quartic term along the weakest direction (held,
    lambda > 2), and a direction below the SVD threshold (held without probing, lambda = inf)."""
    rng = np.random.default_rng(0)
    n = 5
    A = rng.standard_normal((n, n))
    Mi = A @ A.T + np.diag([1e-6, 1.0, 2.0, 3.0, 4.0])
    g = rng.standard_normal(n)
    p0 = rng.standard_normal(n)
    opts = FitOptions()
    bounds = (np.full(n, -np.inf), np.full(n, np.inf))
    dec = solver._decompose(Mi, opts.svd_threshold)

    def quadratic(p):
        dp = p - p0
        return 0.5 * dp @ Mi @ dp - g @ dp

    assert solver._probe(dec, Mi, g, p0, 0.0, bounds, quadratic, n, opts) == []
    d, U, s, Vt, keep = dec
    k = int(np.argmin(s))
    w = Vt[k] * d * np.sqrt(s[k])  # w^T delta_k = 1 at one sigma along direction k

    def quartic(p):
        return quadratic(p) + 3.0 * (w @ (p - p0)) ** 4

    ((held, lam),) = solver._probe(dec, Mi, g, p0, 0.0, bounds, quartic, n, opts)
    assert held == k and lam == pytest.approx(7.0)
    singular = (d, U, np.where(np.arange(n) == k, 1e-12 * s.max(), s), Vt, keep)
    ((held, lam),) = solver._probe(singular, Mi, g, p0, 0.0, bounds, quadratic, n, opts)
    assert held == k and np.isinf(lam)


# --- a joint fit's swings in threads ---------------------------------------------------------------

def _count_swing_threads(monkeypatch) -> list[bool]:
    """A list that each evaluation of a joint fit's swings appends to: whether it ran in a swing thread."""
    calls = []
    original = solver.each_swing

    def counting(fn, items, concurrent):
        def where(x):
            calls.append(threading.current_thread().name.startswith("station-swing"))
            return fn(x)
        return original(where, items, concurrent)

    monkeypatch.setattr(solver, "each_swing", counting)
    return calls


def _joint_numbers(monkeypatch, threads: str):
    from station.estimation import fit_joint
    from station.simulation import simulate
    monkeypatch.setenv("STATION_SWING_THREADS", threads)
    rig = load_preset("beaver")
    data = [(simulate(rig, preset_truth("beaver"), seed=seed, seconds=30.0), rig) for seed in (1, 2, 3)]
    calls = _count_swing_threads(monkeypatch)
    res = fit_joint(data, "linear")
    return ([(p.name, p.value) for r in res for p in r.params],
            [sorted(r.sigma.items()) for r in res], [sorted(r.sigma_corrected.items()) for r in res], calls)


def test_a_joint_fits_swings_in_threads_give_the_serial_numbers_bit_for_bit(monkeypatch):
    """The swings of a joint fit are independent blocks: evaluated in threads (STATION_SWING_THREADS
    = 3, by the ahead-of-time twins where they are built, which release the GIL, else by the JIT)
    the estimates, the Cramer-Rao and the corrected sigmas are those of the serial fit (= 1), float
    for float, and the threads were used (the linear model's tangent path is concurrent); by the
    JIT kernels in the threads too. Only twins that hold the GIL (a module built before they
    released it), with the JIT kernels not loaded, make a joint fit of fewer than
    THREADS_PAY_SWINGS swings run serially (no numba initialisation to pay for the threads)."""
    from station import _aot
    threaded = _joint_numbers(monkeypatch, "3")
    serial = _joint_numbers(monkeypatch, "1")
    assert threaded[:3] == serial[:3]
    assert any(threaded[3]) and not any(serial[3])   # evaluations that could run in threads did
    with monkeypatch.context() as m:
        m.setattr(_aot, "load", lambda: None)   # the JIT in the threads
        jit = _joint_numbers(m, "3")
    assert jit[:3] == serial[:3] and any(jit[3])
    if _aot.load() is not None:
        assert _aot.releases_gil()   # every module this version builds
        monkeypatch.setattr(_aot, "releases_gil", lambda: False)
        monkeypatch.setattr(_aot, "jit_loaded", lambda: False)
        assert not any(_joint_numbers(monkeypatch, "3")[3])


def test_complex_step_sensitivities_never_run_in_threads(monkeypatch):
    """Two parallel (prange) kernels launched at once abort the process under numba's workqueue
    threading layer: the linear model's complex-step blocks never run beside another swing; the
    default model's kernels do only where the twins release the GIL (a swing thread runs each
    twin serially in itself)."""
    from station import _aot
    lin = get_variant("linear")
    assert lin.concurrent_sensitivities(26, 600)
    assert not lin.concurrent_sensitivities(26, 600_000)          # a long record: complex-step blocks
    default = get_variant("linear+nonlinear-kinematics")
    assert default.concurrent_sensitivities(26, 600) == _aot.releases_gil()
    monkeypatch.setattr(_aot, "releases_gil", lambda: False)
    assert not default.concurrent_sensitivities(26, 600)


def _default_joint(monkeypatch, threads: str):
    from station.estimation import FitOptions, default_model, fit_joint
    from station.io.presets import simulate_preset
    monkeypatch.setenv("STATION_SWING_THREADS", threads)
    data = [simulate_preset("beaver", 10.0, seed=seed, physics="exact") for seed in (1, 2)]
    model = default_model(data[0][0])
    calls = _count_swing_threads(monkeypatch)
    res = fit_joint([(series, rig) for rig, series in data], model, options=FitOptions(max_iterations=3))
    return ([(p.name, p.value) for r in res for p in r.params], [sorted(r.sigma.items()) for r in res], calls)


def test_the_default_model_s_joint_fit_in_threads_gives_the_serial_numbers(monkeypatch):
    """The default model's swings in threads (its twins serially in each thread): the serial
    fit's numbers float for float. With its parallel kernels by the JIT in the threads (no twins,
    the swings made concurrent all the same), they run one at a time (station._aot.run's lock):
    the same numbers, no abort."""
    from station import _aot
    from station.model.extended import ExtendedModel
    serial = _default_joint(monkeypatch, "1")
    assert not any(serial[2])
    if _aot.releases_gil():
        threaded = _default_joint(monkeypatch, "2")
        assert threaded[:2] == serial[:2] and any(threaded[2])
    with monkeypatch.context() as m:
        m.setattr(_aot, "load", lambda: None)
        m.setattr(ExtendedModel, "concurrent_sensitivities", lambda self, *a: True)
        jit = _default_joint(m, "2")
    assert jit[:2] == serial[:2] and any(jit[2])


# --- a joint fit's information matrix by its blocks -----------------------------------------------

def _arrow_matrix(rng, shared: int, own: tuple[int, ...]):
    """A positive-definite arrow matrix (Arrow) on `shared` + sum(own) parameters, scaled per
    parameter as information matrices are, and each swing's positions."""
    n = shared + sum(own)
    Mi = np.zeros((n, n))
    a = shared
    places = []
    for k in own:
        idx = np.r_[np.arange(shared), np.arange(a, a + k)]
        X = rng.standard_normal((3 * idx.size, idx.size))
        Mi[np.ix_(idx, idx)] += X.T @ X
        places.append(idx)
        a += k
    scale = 10.0 ** rng.uniform(-4, 6, n)
    return Mi * np.outer(scale, scale), places


def test_an_arrow_matrix_is_inverted_by_its_blocks_as_the_svd_does():
    """decompose on a joint fit's arrow matrix: its block inverse is the dense SVD's pseudo-inverse
    (to 1e-11 relative, the matrix's condition ~1e3 x rounding), every candidate step is the dense
    path's, and a swing's own block made singular (a direction the SVD drops) falls back to the
    dense SVD, which reports the dropped direction."""
    rng = np.random.default_rng(3)
    opts = FitOptions()
    Mi, places = _arrow_matrix(rng, 5, (21, 19, 21, 22))
    arrow = solver.Arrow.of(places, Mi.shape[0])
    assert arrow.shared.tolist() == [0, 1, 2, 3, 4] and [o.size for o in arrow.own] == [21, 19, 21, 22]
    g = rng.standard_normal(Mi.shape[0]) * np.sqrt(np.diag(Mi))
    block = solver.decompose(Mi, opts.svd_threshold, arrow=arrow)
    dense = solver._decompose(Mi, opts.svd_threshold)
    assert isinstance(block, solver.BlockInverse)
    names = [f"p{k}" for k in range(Mi.shape[0])]
    inv_b, dropped_b = solver.pseudo_inverse(block, names)
    inv_d, dropped_d = solver.pseudo_inverse(dense, names)
    assert dropped_b == dropped_d == ()
    d = np.sqrt(np.diag(inv_d))
    assert np.max(np.abs(inv_b - inv_d) / np.outer(d, d)) < 1e-11
    for cb, cd in zip(solver._steps(block, g), solver._steps(dense, g)):
        assert np.max(np.abs(cb - cd) * np.sqrt(np.diag(Mi))) < 1e-11 * np.linalg.norm(cd * np.sqrt(np.diag(Mi)))
    # the last swing's last parameter made (numerically) redundant: the SVD must decide
    singular = Mi.copy()
    last = places[-1]
    singular[last[-1], :] = singular[last[-2], :]
    singular[:, last[-1]] = singular[:, last[-2]]
    dec = solver.decompose(singular, opts.svd_threshold, arrow=arrow)
    assert not isinstance(dec, solver.BlockInverse)
    assert len(solver.pseudo_inverse(dec, names)[1]) == 1
    # with held directions, and for one swing, the dense decomposition as before
    C = np.zeros((Mi.shape[0], 1))
    C[0, 0] = 1.0
    assert not isinstance(solver.decompose(Mi, opts.svd_threshold, C, arrow), solver.BlockInverse)
    assert solver.Arrow.of(places[:1], Mi.shape[0]) is None
    assert solver.Arrow.of(places[:2] + [None], Mi.shape[0]) is None


@pytest.mark.parametrize("shared, own", [(0, (30, 40)), (5, (0, 40, 30))])
def test_the_block_inverse_of_an_arrow_without_shared_or_own_parameters(shared, own):
    """Edge cases of the arrow: no shared parameter (block diagonal), a swing with no parameter of its
    own (every one shared): the block inverse is the inverse to rounding."""
    Mi, places = _arrow_matrix(np.random.default_rng(1), shared, own)
    dec = solver.decompose(Mi, FitOptions().svd_threshold, arrow=solver.Arrow.of(places, Mi.shape[0]))
    assert isinstance(dec, solver.BlockInverse)
    inv = np.linalg.inv(Mi)
    d = np.sqrt(np.diag(inv))
    assert np.max(np.abs(dec.inverse - inv) / np.outer(d, d)) < 1e-11


def test_a_joint_fit_by_the_block_inverse_gives_the_dense_svd_s_numbers(monkeypatch):
    """Three swings (68 free parameters: the arrow path): the estimates, Cramer-Rao and corrected
    sigmas are those of the same fit with the dense SVD throughout, to 1e-9 relative, and the block
    inverse was used."""
    monkeypatch.setenv("STATION_SWING_THREADS", "1")
    kinds = []
    original = solver.decompose

    def spy(*args, **kwargs):
        dec = original(*args, **kwargs)
        kinds.append(isinstance(dec, solver.BlockInverse))
        return dec

    monkeypatch.setattr(solver, "decompose", spy)
    block = _joint_numbers(monkeypatch, "1")
    assert kinds and all(kinds)
    monkeypatch.setattr(solver, "ARROW_MIN", 10 ** 9)
    kinds.clear()
    dense = _joint_numbers(monkeypatch, "1")
    assert kinds and not any(kinds)
    for a, b in zip(block[0], dense[0]):
        assert a[0] == b[0] and a[1] == pytest.approx(b[1], rel=1e-9, abs=1e-12)
    for which in (1, 2):
        for ra, rb in zip(block[which], dense[which]):
            for (na, sa), (nb, sb) in zip(ra, rb):
                assert na == nb and sa == pytest.approx(sb, rel=1e-9)


def test_the_covariance_is_the_information_inverted_at_the_optimum(beaver):
    """The Cramer-Rao covariance a converged fit reports is the pseudo-inverse of the information
    matrix at its final values, recomputed here from the sensitivities there and the noise the
    residuals give (eqs. (7)-(8)): bit for bit, where the solver takes its last iteration's
    decomposition instead of decomposing the same matrix again."""
    rig, _, series = beaver
    result = fit(series, rig)
    assert result.converged and result.reason.startswith("the next step")
    prob = Problem(get_variant("linear"), series, rig)
    free = list(result.covariance.names)
    y, mom = prob.moments(result.params.values(), free)
    Mi, _ = mom.information(prob.noise_var(prob.residuals(y)))
    cov, _ = solver.pseudo_inverse(solver.decompose(Mi, FitOptions().svd_threshold), free)
    np.testing.assert_array_equal(result.covariance.matrix, cov)


def test_a_swing_s_error_reaches_the_solver_once_every_swing_ended(monkeypatch):
    """The swings evaluated in threads (solver.each_swing): an error of one swing reaches the
    caller as itself, and only once every other swing's evaluation has ended (a line search goes
    on to its next trial with no earlier evaluation still running beside it)."""
    from conftest import assert_error_waits_for_every_part
    monkeypatch.setenv("STATION_SWING_THREADS", "3")
    monkeypatch.setattr(solver, "THREADS_PAY_SWINGS", 0)
    assert_error_waits_for_every_part(lambda part, ks: solver.each_swing(part, ks, True),
                                      FitError("swing 1 diverged"))
    assert solver.each_swing(lambda k: 2 * k, range(4), True) == [0, 2, 4, 6]   # in order
