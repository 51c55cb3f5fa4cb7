"""The diagnosis: show what the model gets wrong, name the cause, extend the model, measure the gain.

Starting from a fit of the base model (the station's default for the rig, or one named):

1. Residual analysis (station.diagnosis.residuals): per channel the level against the resolution,
   whiteness and spectral lines located among the mode frequencies.
2. Gross unit errors first: rates logged in deg/s but declared rad/s (or the reverse), specific
   forces in g: each is a refit with the gyro (accelerometer) scale fixed at the unit's factor; a
   unit is named only if its likelihood is better by far more than any hypothesis could be by chance.
   The diagnosis then stops: the data must be declared in their unit before anything else is tested.
3. Every hypothesis of station.model.hypotheses not in the model: a score (Lagrange-multiplier) test
   at the current fit, from one evaluation of the model with every hypothesis's parameters at their
   null values:

       LM = g_h^T (I_hh - I_hb I_bb^-1 I_bh)^-1 g_h  ~  chi^2(k_h)

   with g and I the gradient and information of the likelihood (the solver's, R fixed), b the free
   parameters of the current fit, h the hypothesis's k_h tested parameters.
4. The leading hypotheses (smallest score p-values, up to `refits`) are refitted; the likelihood
   ratio LR = 2 (J_current - J_extended) ~ chi^2(k_h), with AIC and BIC. The best is accepted if its
   LR p-value is below `alpha` (default 1e-3 per test: with ten hypotheses a family-wise level of
   about 1 %); the model is extended, and steps 3-4 repeat until nothing significant is left.
   LR's chi-square law assumes white residuals under the extended model. When they are coloured
   (a model error none of the hypotheses removes, as in real data), the naive LR overstates the
   evidence by the residuals' correlation length; it is scaled down (Satorra & Bentler) by

       c = tr(P_hh^-1 P_c,hh) / k_h  (at least 1)

   with P the extended fit's Cramer-Rao covariance and P_c its coloured-residual one (Morelli &
   Klein: station.estimation.solver.coloured_middle) of the tested parameters: c ~ 1 for white
   residuals, the variance inflation of the tested parameters otherwise. And the gain must be the
   hypothesis's: if its parameters stay at their null values within their sigma (the Wald statistic
   is not significant), the refit has found a better optimum of the current model instead, which
   the diagnosis continues from without accepting the hypothesis.
5. What is left over: every channel still not white or above its resolution, with its lines and
   where they lie, is reported as unexplained, never forced onto the nearest name.

The report gives, per accepted step, the evidence (statistic, p-value, AIC and BIC change), the
residual RMS and whiteness before and after, and how far each inertia estimate moved in its sigma.
"""
from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np

from ..constants import INERTIA
from ..errors import DataError, FitError, StationError
from ..estimation import FitOptions, FitResult, Problem, fit
from ..estimation.start import start_parameters
from ..model import EXTENSIONS, get_variant
from ..params import FIXED, FREE, ParameterSet
from ..rig import Rig
from . import chi2
from ..series import CHANNELS, ImuSeries
from .residuals import ResidualReport, analyse_fit

DEFAULT_ALPHA = 1e-3
"""Significance level of each likelihood-ratio test [-]."""
REPORT_ALPHA = 0.002
"""False-alarm probability of each channel's verdict in the residual report (six channels: about
1.2 % that white residuals are reported not white somewhere) [-]."""
UNIT_FACTORS = {"gyro-scale": (("deg/s logged as rad/s", 180 / math.pi), ("rad/s logged as deg/s", math.pi / 180)),
                "accel-scale": (("g logged as m/s^2", 1 / 9.80665), ("m/s^2 logged as g", 9.80665))}
"""Unit errors tried first: the factor the data are off by."""
RIVAL_FRACTION = 0.75
"""A hypothesis beside the leading one is refitted only if the logarithm of its score test's p-value
is at least this fraction of the leader's (the score test ranks; the refits decide between rivals
as close as a wrong pendulum length and a wrong clock)."""
RIVAL_ITERATIONS = 8
"""Iterations a rival refit gets before it must beat the leader's likelihood ratio to go on."""
REFIT_FROM_BASE_ITERATIONS = 12
"""Iterations of the refit from the current fit when the extension has start points of its own."""
UNIT_TRIGGER = 100.0
"""Unit errors are tried when some channel's residual RMS exceeds this many resolutions [-]
(a deg/s log declared rad/s leaves ~1000, an ordinary push's second-order terms ~30)."""
UNIT_MIN_LR = 1e3
"""A unit error is named when its likelihood ratio exceeds this [-] (far beyond any chance)."""


@dataclass(frozen=True)
class Candidate:
    """A hypothesis's score test at the current fit: statistic LM [-], degrees of freedom, p-value
    and its natural logarithm (which does not underflow: the ranking uses it)."""

    name: str
    statistic: float
    dof: int
    p_value: float
    log_p: float = 0.0


@dataclass(frozen=True)
class Step:
    """One accepted extension with its evidence and gain.

    statistic, dof, p_value : the likelihood-ratio test (LR / colour_factor, see the module
    docstring);  delta_aic, delta_bic : extended minus current (negative: better; from the raw LR);  log_likelihood_before/after [nats];  residual_rms_before/after:
    per channel [rad/s, m/s^2];  white_before/after per channel;  shift_sigma: how far each
    inertia estimate moved, in the extended fit's sigma;  estimates: the tested parameters' values
    and sigmas;  note: e.g. the unit error named;  colour_factor : c of the module docstring [-]
    """

    accepted: str
    statistic: float
    dof: int
    p_value: float
    delta_aic: float
    delta_bic: float
    log_likelihood_before: float
    log_likelihood_after: float
    residual_rms_before: dict[str, float]
    residual_rms_after: dict[str, float]
    white_before: dict[str, bool]
    white_after: dict[str, bool]
    shift_sigma: dict[str, float]
    estimates: dict[str, tuple[float, float]]
    note: str = ""
    colour_factor: float = 1.0


@dataclass(frozen=True)
class Unexplained:
    """A residual no hypothesis explains: the channel, what (not white / above resolution / a line),
    and the line's frequency [Hz] and location label where there is one."""

    channel: str
    what: str
    frequency: float | None = None
    location: str | None = None
    text: str = ""


@dataclass
class Diagnosis:
    """The diagnosis of one swing (see the module docstring).

    base_model, final_model : model names;  accepted : extension names in the order accepted
    steps : one Step per accepted extension;  candidates : the first round's score tests, best first
    rounds : every round's score tests;  unexplained : what is left;  fit : the final model's fit
    base_fit : the base model's (None if it could not fit the data at all: see notes)
    residuals_before/after : ResidualReport of the two;  alpha : the level
    """

    base_model: str
    final_model: str
    accepted: list[str]
    steps: list[Step]
    candidates: list[Candidate]
    rounds: list[list[Candidate]]
    unexplained: list[Unexplained]
    fit: FitResult
    base_fit: FitResult | None
    residuals_before: ResidualReport | None
    residuals_after: ResidualReport
    alpha: float = DEFAULT_ALPHA
    notes: list[str] = field(default_factory=list)

    @property
    def rejected_base(self) -> bool:
        """True if the base model was extended (some hypothesis was significant)."""
        return bool(self.accepted)


def colour_factor(res: FitResult, tested: Sequence[str]) -> float:
    """c = tr(P_hh^-1 P_c,hh) / k_h, at least 1: how much coloured residuals inflate the variance
    of the tested parameters of the fit `res` (module docstring, step 4) [-]."""
    names = [t for t in tested if t in res.sigma]
    if not names or res.covariance_corrected is None:
        return 1.0
    i = [res.covariance.names.index(t) for t in names]
    P = res.covariance.matrix[np.ix_(i, i)]
    Pc = res.covariance_corrected.matrix[np.ix_(i, i)]
    d = np.sqrt(np.maximum(np.diag(P), 1e-300))
    c = float(np.trace(np.linalg.pinv(P / np.outer(d, d), rcond=1e-10) @ (Pc / np.outer(d, d)))) / len(names)
    return max(c, 1.0) if math.isfinite(c) else 1.0


def wald_statistic(res: FitResult, ext, rig: Rig) -> float:
    """W = d^T P_c,hh^-1 d [-]: how far the tested parameters of the fit `res` lie from the
    extension's null values d = theta_h - null, in their coloured-residual covariance (the
    Cramer-Rao one where that is not available); ~ chi^2(k_h) if the extension is not there."""
    null = ext.null(rig)
    names = [t for t in ext.tested if t in res.sigma]
    if not names:
        return 0.0
    cov = res.covariance_corrected or res.covariance
    i = [cov.names.index(t) for t in names]
    P = cov.matrix[np.ix_(i, i)]
    d = np.array([res.params[t].value - null[t] for t in names])
    sd = np.sqrt(np.maximum(np.diag(P), 1e-300))
    w = float((d / sd) @ np.linalg.pinv(P / np.outer(sd, sd), rcond=1e-10) @ (d / sd))
    return max(w, 0.0) if math.isfinite(w) else math.inf


def _loglik(res: FitResult) -> float:
    """The concentrated log-likelihood of a fit [nats] (minus the solver's cost J)."""
    return -res.history[-1].cost


def _n_data(res: FitResult) -> int:
    return int(np.isfinite(res.residuals).sum())


def _k_free(res: FitResult) -> int:
    return len(res.sigma)


def _rms(res: FitResult) -> dict[str, float]:
    return {c: res.residual_rms[c] for c in CHANNELS}


def _white(rep: ResidualReport) -> dict[str, bool]:
    return {c: bool(rep[c].white) if rep[c].present else True for c in CHANNELS}


def _extended_name(model: str, ext: str) -> str:
    return model + "+" + ext


def _has(model: str, ext: str) -> bool:
    return ext in model.split("+")[1:]


def _start_from(res: FitResult, model: str, rig: Rig, test: str | None = None) -> ParameterSet:
    """The parameter set of `model` started at the fit `res` (its values and statuses), the extension
    `test`'s tested parameters at their null values and free."""
    mdl = get_variant(model)
    ps = mdl.default_parameters(rig)
    vals = {p.name: p.value for p in res.params if p.name in ps}
    ps = ps.with_values(vals)
    for p in res.params:
        if p.name in ps and ps[p.name].status != p.status and p.status != "excluded":
            ps = ps.with_status(p.name, p.status, p.reason)
    if test is not None:
        ext = EXTENSIONS[test]()
        ps = ps.with_values(ext.null(rig))
        for n in ext.tested:
            ps = ps.with_status(n, FREE)
    return ps


def score_tests(res: FitResult, series: ImuSeries, rig: Rig, names: Sequence[str]) -> list[Candidate]:
    """The score test of each extension in `names` at the fit `res` (its model), best first."""
    if not names:
        return []
    full = res.model + "".join(f"+{n}" for n in names)
    mdl = get_variant(full)
    ps = mdl.default_parameters(rig)
    ps = ps.with_values({p.name: p.value for p in res.params if p.name in ps})
    tested = {}
    for n in names:
        ext = EXTENSIONS[n]()
        ps = ps.with_values(ext.null(rig))
        tested[n] = [t for t in ext.tested]
    base_free = [n for n in res.sigma]
    cols = base_free + [t for n in names for t in tested[n] if t not in base_free]
    prob = Problem(mdl, series, rig)
    y0, mom = prob.moments(ps, cols, retain=0)
    v = prob.residuals(y0)
    Mi, g = mom.information(prob.noise_var(v))
    nb = len(base_free)
    out = []
    for n in names:
        idx = [cols.index(t) for t in tested[n]]
        b = list(range(nb))
        Ibb = Mi[np.ix_(b, b)]
        Ihb = Mi[np.ix_(idx, b)]
        Ihh = Mi[np.ix_(idx, idx)]
        # the efficient information of the tested parameters, by the SVD pseudo-inverse of I_bb
        d = np.sqrt(np.maximum(np.diag(Ibb), 1e-300))
        Ibb_pinv = np.linalg.pinv(Ibb / np.outer(d, d), rcond=1e-12) / np.outer(d, d)
        eff = Ihh - Ihb @ Ibb_pinv @ Ihb.T
        gh = g[idx] - Ihb @ (Ibb_pinv @ g[b])
        de = np.sqrt(np.maximum(np.abs(np.diag(eff)), 1e-300))
        lm = float((gh / de) @ np.linalg.pinv(eff / np.outer(de, de), rcond=1e-10) @ (gh / de))
        k = len(idx)
        lm = max(lm, 0.0)
        out.append(Candidate(n, lm, k, float(chi2.sf(lm, k)), float(chi2.logsf(lm, k))))
    out.sort(key=lambda c: (c.log_p, -c.statistic / c.dof))
    return out


def _refit(res: FitResult, series: ImuSeries, rig: Rig, ext: str, options: FitOptions | None) -> FitResult:
    """The extended model fitted from the current fit (the tested parameters at their null values),
    and from the extension's own start points (station.model.extended.Extension.start_points); the
    best converged fit (highest likelihood)."""
    model = _extended_name(res.model, ext)
    ps = _start_from(res, model, rig, ext)
    mdl = get_variant(model)
    starts = []
    for tested, rig_s, series_s in EXTENSIONS[ext]().start_points(rig, series, res.params.values()):
        try:
            start = start_parameters(mdl.start_model(), rig_s, series_s,
                                     params=mdl.start_model().default_parameters(rig_s))
        except StationError:
            continue
        starts.append(ps.with_values({k: v for k, v in start.values().items() if k in ps}).with_values(tested))
    best = None
    # the extension's own start points first; from the current fit, with fewer iterations if they exist
    limit = (options or FitOptions()).max_iterations
    base_opts = options if not starts else FitOptions(max_iterations=min(limit, REFIT_FROM_BASE_ITERATIONS))
    for ps_k, opts_k in [(s_, options) for s_ in starts] + [(ps, base_opts)]:
        if ps_k is ps and best is not None and best.converged:
            break       # an own start point converged: the current fit's valley is the wrong one
        try:
            other = fit(series, rig, model=model, params=ps_k, options=opts_k)
        except StationError:
            continue
        if best is None or (other.converged, _loglik(other)) > (best.converged, _loglik(best)):
            best = other
    if best is None:
        raise FitError(f"the refit with {ext} failed from every start")
    return best


def _unit_errors(base: FitResult | None, base_model: str, series: ImuSeries, rig: Rig,
                 options: FitOptions | None):
    """The best unit-error refit, if one is far better than the base fit (or the base model could
    not fit at all): (name, note, fit, likelihood ratio) or None."""
    best = None
    for ext, units in UNIT_FACTORS.items():
        cols = slice(0, 3) if ext == "gyro-scale" else slice(3, 6)
        if not np.isfinite(series.y[:, cols]).any():
            continue
        for note, factor in units:
            scaled = ImuSeries(series.t, series.y.copy(), series.t_acq, dict(series.meta))
            scaled.y[:, cols] /= factor
            model = _extended_name(base_model, ext)
            mdl = get_variant(model)
            try:
                start = start_parameters(mdl.start_model(), rig, scaled)
            except StationError:
                continue
            ps = mdl.default_parameters(rig).with_values(start.values())
            chans = ("p", "q", "r") if ext == "gyro-scale" else ("ax", "ay", "az")
            for c in chans:
                ps = ps.with_values({f"k_{c}": factor - 1.0}).with_status(f"k_{c}", FIXED, f"unit error: {note}")
            try:
                res = fit(series, rig, model=model, params=ps, options=options)
            except StationError:
                continue
            if not res.converged:
                continue
            lr = math.inf if base is None else 2.0 * (_loglik(res) - _loglik(base))
            if lr > UNIT_MIN_LR and (best is None or lr > best[3] or (lr == best[3] and _loglik(res) > _loglik(best[2]))):
                best = (ext, note, res, lr)
    return best


def diagnose(series: ImuSeries, rig: Rig, base_model: str | None = None, *, alpha: float = DEFAULT_ALPHA,
             max_steps: int = 4, refits: int = 3, hypotheses: Sequence[str] | None = None,
             options: FitOptions | None = None, progress: Callable[[str], None] | None = None) -> Diagnosis:
    """Diagnose one swing (see the module docstring); returns a Diagnosis.

    base_model : the model to start from (default: the station's default for this rig,
                 station.estimation.workflow.default_model)
    alpha : level of each likelihood-ratio test;  max_steps : extensions accepted at most
    refits : hypotheses refitted per round;  hypotheses : the names considered (default: all)
    progress : called with a line of text per stage
    """
    from ..estimation.workflow import default_model
    say = progress or (lambda _msg: None)
    base_model = base_model or default_model(rig)
    names = list(EXTENSIONS) if hypotheses is None else list(hypotheses)
    unknown = [n for n in names if n not in EXTENSIONS]
    if unknown:
        raise StationError(f"unknown hypothesis(es) {unknown} (expected: {', '.join(EXTENSIONS)})")
    say(f"fitting the base model {base_model}")
    steps: list[Step] = []
    rounds: list[list[Candidate]] = []
    notes: list[str] = []
    try:
        base = fit(series, rig, model=base_model, options=options)
        base_error = None
    except (DataError, FitError) as e:      # e.g. rates in deg/s: the base model cannot fit at all
        base, base_error = None, e
        notes.append(f"the base model {base_model} could not fit the data: {e}")
    current = base
    rep_base = analyse_fit(base, rig, alpha=REPORT_ALPHA) if base is not None else None
    nan_rms = {c: math.nan for c in CHANNELS}

    def step_for(ext: str, new: FitResult, lr: float, k: int, rep_new: ResidualReport, note: str = "",
                 c: float = 1.0) -> Step:
        n = _n_data(new)
        shift = {p: (new.params[p].value - current.params[p].value) / new.sigma[p]
                 for p in INERTIA if current is not None and p in new.sigma and new.sigma[p] > 0}
        tested = EXTENSIONS[ext].tested
        est = {t: (new.params[t].value, new.sigma.get(t, float("nan"))) for t in tested if t in new.params}
        before = current is not None
        return Step(ext, lr / c, k, float(chi2.sf(max(lr / c, 0.0), k)), 2 * k - lr, k * math.log(n) - lr,
                    _loglik(current) if before else -math.inf, _loglik(new),
                    _rms(current) if before else nan_rms, _rms(new),
                    _white(analyse_fit(current, rig, alpha=REPORT_ALPHA)) if before else {c: False for c in CHANNELS},
                    _white(rep_new), shift, est, note, c)

    # gross unit errors first
    if any(n in UNIT_FACTORS for n in names):
        ratio = math.inf if base is None else max(
            (base.residual_rms[c] / rig.resolution[j] for j, c in enumerate(CHANNELS)
             if math.isfinite(base.residual_rms[c])), default=0.0)
        if ratio > UNIT_TRIGGER or base is None or not base.converged:
            say("the base model does not explain the data at all: trying the unit errors")
            found = _unit_errors(base, base_model, series, rig, options)
            if found is not None:
                ext, note, new, lr = found
                rep_new = analyse_fit(new, rig, alpha=REPORT_ALPHA)
                steps.append(step_for(ext, new, lr, 3, rep_new, f"unit error: {note}"))
                notes.append(f"{ext}: {note}; declare the unit (station import --map) and diagnose "
                             "again: the other hypotheses were not tested on mis-declared data")
                current = new
                max_steps = 0
    if current is None:
        raise base_error
    for _ in range(max_steps):
        todo = [n for n in names if not _has(current.model, n)]
        if not todo:
            break
        say(f"score tests of {len(todo)} hypotheses at {current.model}")
        try:
            cands = score_tests(current, series, rig, todo)
        except FitError as e:
            notes.append(f"score tests failed: {e}")
            break
        rounds.append(cands)
        leading = [c for c in cands if c.p_value < alpha][:refits]
        if not leading:
            break
        # a rival is refitted only when its evidence (log p) compares with the leader's
        leading = [c for c in leading if c.log_p <= RIVAL_FRACTION * leading[0].log_p]
        tried = []
        for i, c in enumerate(leading):
            say(f"refitting with {c.name}")
            # the leader to convergence; a rival first for RIVAL_ITERATIONS, and further only if its
            # likelihood ratio by then beats the best converged one (it only grows with iterations)
            best_lr = max((-t[1] for t in tried), default=-math.inf)
            opts = options if i == 0 else FitOptions(max_iterations=RIVAL_ITERATIONS)
            try:
                new = _refit(current, series, rig, c.name, opts)
                lr = 2.0 * (_loglik(new) - _loglik(current))
                if not new.converged and i > 0 and lr > best_lr:
                    new = fit(series, rig, model=new.model, params=new.params, options=options)
                    lr = 2.0 * (_loglik(new) - _loglik(current))
            except StationError:
                continue
            if not new.converged:
                continue
            tried.append((float(chi2.sf(max(lr, 0.0), c.dof)), -lr, c, new, lr))
        # the rivals are ranked by their likelihood ratios; the best is then tested at the level alpha
        # with its ratio scaled for coloured residuals (module docstring, step 4)
        tried.sort(key=lambda x: (x[0], x[1]))
        if not tried or tried[0][0] >= alpha:
            break
        _, _, cand, new, lr_raw = tried[0]
        cf = colour_factor(new, EXTENSIONS[cand.name].tested)
        if chi2.sf(max(lr_raw / cf, 0.0), cand.dof) >= alpha:
            notes.append(f"{cand.name} would be significant on white residuals (likelihood ratio {lr_raw:.1f}) "
                         f"but the residuals are coloured (variance inflation {cf:.1f}): not accepted")
            break
        wald = wald_statistic(new, EXTENSIONS[cand.name](), rig)
        if chi2.sf(wald, cand.dof) >= alpha:
            # the likelihood rose, but not by the hypothesis: its parameters stayed at their null values
            # within their sigma. The refit found a better optimum of the current model (real swings
            # whose valleys the start values miss); continue from there, the hypothesis not accepted
            say(f"{cand.name}'s parameters stayed null (Wald {wald:.1f}): refitting {current.model} from there")
            try:
                better = fit(series, rig, model=current.model, params=_start_from(new, current.model, rig),
                             options=options)
            except StationError:
                break
            gain = _loglik(better) - _loglik(current)
            if not better.converged or gain <= 0.5:
                notes.append(f"{cand.name} raised the likelihood (ratio {lr_raw:.1f}) with its parameters at "
                             f"their null values (Wald {wald:.2f} on {cand.dof} dof): not accepted")
                break
            notes.append(f"the refit with {cand.name} found a better optimum of {current.model} "
                         f"({gain:.1f} nats), with {cand.name}'s parameters at their null values "
                         f"(Wald {wald:.2f}): continued from it, {cand.name} not accepted")
            current = better
            continue
        # the accepted model with the extension's own statuses (nonlinear-kinematics: kappa fixed at 1)
        model = new.model
        final_ps = _start_from(new, model, rig)
        ext_obj = EXTENSIONS[cand.name]()
        defaults = get_variant(model).default_parameters(rig)
        for t in ext_obj.tested:
            if defaults[t].status != FREE:
                final_ps = final_ps.with_values({t: defaults[t].value}).with_status(t, defaults[t].status,
                                                                                   defaults[t].reason)
        accepted_fit = fit(series, rig, model=model, params=final_ps, options=options)
        rep_new = analyse_fit(accepted_fit, rig, alpha=REPORT_ALPHA)
        steps.append(step_for(cand.name, new, lr_raw, cand.dof, rep_new, c=cf))
        current = accepted_fit
    rep_final = analyse_fit(current, rig, alpha=REPORT_ALPHA)
    unexplained = []
    for f in rep_final.findings:
        peak = f.peak
        unexplained.append(Unexplained(f.channel, f.kind, None if peak is None else float(peak.frequency),
                                       None if peak is None else peak.location.label, f.text))
    return Diagnosis(base_model, current.model, [s.accepted for s in steps], steps,
                     rounds[0] if rounds else [], rounds, unexplained, current, base, rep_base, rep_final,
                     alpha, notes)
