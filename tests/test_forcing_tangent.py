"""The extended family's trajectory tangent (station.model.forcing_tangent) against complex step.

The default model's sensitivities come from the real trajectory and its tangent; the reference is
the contract's complex step through the same model (every member a complex trajectory). The
trajectory's values are the complex-step propagation's real parts bit for bit, its tangent and
the sensitivities agree to rounding, and a fit lands where the complex-step fit lands."""
import time

import numpy as np
import pytest

from conftest import beaver_swing
from station.estimation import FitOptions, Problem, fit
from station.model import get_variant
from station.model.contract import complex_step_batch
from station.model.equations import INITIAL_STATE
from station.model.extended import ExtendedModel
from station.model import forcing_tangent
from station.model.forcing_tangent import trajectory_tangent
from station.model.propagate import propagate
from station.params import FREE
from station.series import ImuSeries

DEFAULT = "linear+nonlinear-kinematics"
EVERY_FORCE = "linear+nonlinear-kinematics+arm-dynamics+lateral-friction+accel-scale"
LENGTH = "linear+nonlinear-kinematics+pendulum-length"


def _parameters(model, rig, extra=()):
    """Off the truth (no term vanishes by symmetry), with the force extensions' parameters freed."""
    ps = model.default_parameters(rig)
    ps = ps.with_values({"e": 0.03, "Iyz_B": 40.0, "R_l": 2.38, "psi_0": 0.05, "tau_dot_0": 0.04,
                         "rho_x_M": 0.01, "cX": 0.02})
    for n in ("kappa_nl", "mu_l", "arm_mass", "y_M", "bias_ax", "cX", "dIx_B", "Ixz_B", "Ixy_B", "R_o") + tuple(extra):
        if n in ps.values():
            ps = ps.with_status(n, FREE)
    if "mu_l" in ps.values():
        ps = ps.with_values({"mu_l": 0.002, "arm_mass": 15.0})
    return ps


@pytest.fixture(scope="module")
def swing():
    return beaver_swing(0)


def _trajectory_case(swing):
    """(model, values, the trajectory's columns, rig, grid) of every force's model off the truth:
    the system's columns first, then the initial state's (as the model orders them)."""
    rig, series = swing
    model = get_variant(EVERY_FORCE)
    grid = Problem(model, series, rig).grid
    ps = _parameters(model, rig)
    vals, free = ps.values(), ps.free_names()
    dyn = set(model.dynamics_names(vals))
    prop = [n for n in free if n in dyn and n not in INITIAL_STATE] + [n for n in free if n in INITIAL_STATE]
    return model, vals, prop, rig, grid


@pytest.mark.parametrize("name", [DEFAULT, EVERY_FORCE])
def test_trajectory_tangent_is_the_complex_step_propagation(swing, name):
    rig, series = swing
    model = get_variant(name)
    grid = Problem(model, series, rig).grid
    vals = _parameters(model, rig).values()
    free = _parameters(model, rig).free_names()
    dyn = set(model.dynamics_names(vals))
    prop = [n for n in free if n in dyn and n not in INITIAL_STATE] + [n for n in free if n in INITIAL_STATE]
    assert {"kappa_nl", "cX"} <= set(prop)
    xs, ws, dxs, dws = trajectory_tangent(model, vals, prop, rig, grid)
    v, h = complex_step_batch(vals, prop)
    sy, _, gx = model._setup(v, rig)
    xc, wc, member = propagate(sy.F, sy.Gm, sy.jac, sy.dc, sy.x0, grid.h, grid.n_steps,
                               structure=np.stack([v[n] for n in model.structure_names(v)], -1),
                               dynamics=np.stack([v[n] for n in model.dynamics_names(v)], -1), gx=gx)
    xc, wc = xc[member], wc[member]
    np.testing.assert_array_equal(xs, xc[0].real)
    np.testing.assert_array_equal(ws, wc[0].real)
    for c, n in enumerate(prop):
        for mine, ref in ((dxs[:, :, c], xc[1 + c].imag / h[c]), (dws[:, :, c], wc[1 + c].imag / h[c])):
            scale = np.abs(ref).max()
            assert scale > 0, n
            assert np.abs(mine - ref).max() < 1e-11 * scale, n


@pytest.mark.parametrize("name", [DEFAULT, EVERY_FORCE, LENGTH])
def test_sensitivities_are_the_complex_steps(swing, name):
    """Every free parameter, those of the trajectory, of the outputs only, of an output extension."""
    rig, series = swing
    model = get_variant(name)
    prob = Problem(model, series, rig)
    ps = _parameters(model, rig)
    free = ps.free_names()
    assert model._tangent_ready(ps.values(), free, prob.t, prob.grid)
    y_t, S_t = prob.evaluate(ps, free)
    y_c, S_c = model._complex_step_sensitivities(ps.values(), free, prob.t, rig, prob.grid)
    np.testing.assert_allclose(y_t, y_c, rtol=0, atol=1e-13 * np.abs(y_c).max())
    for k, n in enumerate(free):
        scale = np.abs(S_c[k]).max()
        assert scale > 0, n
        assert np.abs(S_t[k] - S_c[k]).max() < 1e-10 * scale, n
    # the blocks the fit takes are the same numbers
    for a, b, y0, S in prob.blocks(ps, free):
        np.testing.assert_array_equal(y0, y_t[a:b])
        np.testing.assert_array_equal(S, S_t[:, a:b])


def test_kappa_at_its_null_still_has_its_sensitivity(swing):
    """The diagnosis tests kappa_nl from 0, where the remainder does not enter the values but its
    derivative does."""
    rig, series = swing
    model = get_variant(DEFAULT)
    prob = Problem(model, series, rig)
    ps = _parameters(model, rig).with_values({"kappa_nl": 0.0})
    free = ps.free_names()
    y_t, S_t = model.sensitivities(ps.values(), free, prob.t, rig, prob.grid)
    y_c, S_c = model._complex_step_sensitivities(ps.values(), free, prob.t, rig, prob.grid)
    k = free.index("kappa_nl")
    assert np.abs(S_c[k]).max() > 0
    np.testing.assert_allclose(S_t, S_c, rtol=0, atol=1e-10 * np.abs(S_c).max())
    np.testing.assert_allclose(y_t, y_c, rtol=0, atol=1e-13 * np.abs(y_c).max())


def test_samples_missing_on_the_grid_still_take_the_tangent(swing):
    """Dropped samples (a 2 s gap, scattered losses) leave the rest on the grid's nodes: the
    tangent's nodes are picked out, the numbers still the complex step's."""
    rig, series = swing
    model = get_variant(DEFAULT)
    keep = np.ones(len(series), bool)
    keep[100:140] = False
    keep[np.random.default_rng(4).choice(len(series), 50, replace=False)] = False
    keep[0] = True
    prob = Problem(model, ImuSeries(series.t[keep], series.y[keep], None, {}), rig)
    ps = _parameters(model, rig)
    free = ps.free_names()
    assert model._tangent_ready(ps.values(), free, prob.t, prob.grid)
    y_t, S_t = model.sensitivities(ps.values(), free, prob.t, rig, prob.grid)
    y_c, S_c = model._complex_step_sensitivities(ps.values(), free, prob.t, rig, prob.grid)
    np.testing.assert_allclose(y_t, y_c, rtol=0, atol=1e-13 * np.abs(y_c).max())
    np.testing.assert_allclose(S_t, S_c, rtol=0, atol=1e-10 * np.abs(S_c).max())


def test_off_grid_samples_and_timing_take_the_complex_step(swing):
    rig, series = swing
    model = get_variant(DEFAULT)
    keep = np.ones(len(series), bool)
    keep[100:140] = False
    t = series.t[keep] + np.random.default_rng(3).uniform(-0.01, 0.01, keep.sum())
    t[0] = series.t[0]
    prob = Problem(model, ImuSeries(t, series.y[keep], None, {}), rig)
    ps = model.default_parameters(rig)
    assert not model._tangent_ready(ps.values(), ps.free_names(), prob.t, prob.grid)
    timed = get_variant(DEFAULT + "+time-offset")
    assert isinstance(timed, ExtendedModel)
    prob = Problem(timed, series, rig)
    ps = timed.default_parameters(rig)
    assert not timed._tangent_ready(ps.values(), ps.free_names(), prob.t, prob.grid)


def test_a_fit_lands_where_the_complex_step_fit_lands(swing, monkeypatch):
    rig, series = swing
    options = FitOptions(max_iterations=6)
    calls = []
    original = forcing_tangent.trajectory_tangent
    monkeypatch.setattr(forcing_tangent, "trajectory_tangent", lambda *a, **k: calls.append(1) or original(*a, **k))
    tangent = fit(series, rig, model=DEFAULT, options=options)
    assert len(calls) >= tangent.iterations   # the fit took the tangent
    monkeypatch.setattr(ExtendedModel, "_tangent_ready", lambda self, *a: False)
    complex_ = fit(series, rig, model=DEFAULT, options=options)
    assert tangent.iterations == complex_.iterations
    a, b = tangent.params.values(), complex_.params.values()
    for n in ("r", "e", "Iy_B", "Iz_B", "Iyz_B", "R_l"):
        assert abs(a[n] - b[n]) < 1e-6 * complex_.sigma[n], n
        assert tangent.sigma[n] == pytest.approx(complex_.sigma[n], rel=1e-9), n


@pytest.mark.parametrize("parts", [2, 3, 7])
def test_the_columns_in_parts_are_the_columns_together(swing, parts):
    """The trajectory's tangent propagated in parts of its columns at once (every part the nominal
    trajectory with its own columns, dealt in turn so that the system's columns spread): the same
    trajectory and tangent as all columns together."""
    model, vals, prop, rig, grid = _trajectory_case(swing)
    one = trajectory_tangent(model, vals, prop, rig, grid, parts=1)
    many = trajectory_tangent(model, vals, prop, rig, grid, parts=parts)
    np.testing.assert_array_equal(one[0], many[0])
    np.testing.assert_array_equal(one[1], many[1])
    for a, b in zip(one[2:], many[2:]):
        np.testing.assert_allclose(b, a, rtol=0, atol=1e-15 * np.abs(a).max())


@pytest.mark.parametrize("threads", [1, 3])
def test_the_kernel_threads_divide_the_work_not_the_numbers(swing, threads, monkeypatch):
    """The trajectory's columns and the outputs' samples divided among 1 or 3 kernel threads (and
    serially in a joint fit's swing thread): the sensitivities of 2 threads, bit for bit."""
    from station import _aot
    rig, series = swing
    model = get_variant(EVERY_FORCE)
    prob = Problem(model, series, rig)
    ps = _parameters(model, rig)
    args = (ps.values(), ps.free_names(), prob.t, rig, prob.grid)
    monkeypatch.setattr(_aot, "kernel_threads", lambda: 2)
    y2, S2 = model.sensitivities(*args)
    monkeypatch.setattr(_aot, "kernel_threads", lambda: threads)
    y, S = model.sensitivities(*args)
    np.testing.assert_array_equal(y, y2)
    np.testing.assert_allclose(S, S2, rtol=0, atol=1e-15 * np.abs(S2).max())
    with _aot.threads():
        ys, Ss = model.sensitivities(*args)
    np.testing.assert_array_equal(ys, y2)
    np.testing.assert_allclose(Ss, S2, rtol=0, atol=1e-15 * np.abs(S2).max())


def test_the_propagation_in_ranges_is_the_propagation_at_once(swing):
    """The trajectory's tangent in ranges of steps, each range's nodes handed on as it ends (the
    exact remainder carried from one range to the next): every node handed on once, in order,
    final when handed on, and the trajectory and tangent of one call over every step bit for bit;
    the columns' padding to whole vectors is left out of what it returns."""
    model, vals, prop, rig, grid = _trajectory_case(swing)
    assert len(prop) % forcing_tangent.VECTOR_COLUMNS   # a case with padding
    whole = trajectory_tangent(model, vals, prop, rig, grid)
    assert whole[2].shape == (grid.n_steps + 1, 8, len(prop))
    seen, copies = [], []

    def on_nodes(a, b, xs, ws, dx, dw):
        seen.append((a, b))
        copies.append([arr[a:b].copy() for arr in (xs, ws, dx, dw)])

    ranged = trajectory_tangent(model, vals, prop, rig, grid, on_nodes=on_nodes)
    assert len(seen) == forcing_tangent.RANGES
    assert seen[0][0] == 0 and seen[-1][1] == grid.n_steps + 1
    assert all(b == a2 for (_, b), (a2, _) in zip(seen, seen[1:]))
    for a, b in zip(whole, ranged):
        np.testing.assert_array_equal(a, b)
    for (a, b), parts in zip(seen, copies):   # what was handed on is what the end holds
        for arr, part in zip(whole, parts):
            np.testing.assert_array_equal(arr[a:b], part)


def test_the_outputs_beside_the_propagation_are_the_outputs_after_it(swing, monkeypatch):
    """The outputs of the nodes propagated so far computed in a kernel thread while the
    propagation goes on (two kernel threads): the sensitivities of the outputs after the
    propagation (one kernel thread), bit for bit, and the path taken is the one meant."""
    from station import _aot
    rig, series = swing
    model = get_variant(EVERY_FORCE)
    prob = Problem(model, series, rig)
    ps = _parameters(model, rig)
    args = (ps.values(), ps.free_names(), prob.t, rig, prob.grid)
    taken = []
    original = ExtendedModel._pipelined
    monkeypatch.setattr(ExtendedModel, "_pipelined", lambda self, *a: taken.append(1) or original(self, *a))
    monkeypatch.setattr(_aot, "kernel_threads", lambda: 1)
    y1, S1 = model.sensitivities(*args)
    assert not taken
    monkeypatch.setattr(_aot, "kernel_threads", lambda: 2)
    y2, S2 = model.sensitivities(*args)
    assert taken
    np.testing.assert_array_equal(y2, y1)
    np.testing.assert_array_equal(S2, S1)


def test_a_failure_beside_the_propagation_reaches_the_caller_after_every_range_ended(swing, monkeypatch):
    """An error in the outputs' thread (here: the third range's kernel) reaches the caller of the
    sensitivities as itself, once the propagation and every range handed on have ended (no
    kernel thread is left writing into arrays the caller lets go)."""
    from station import _aot
    from station.model import extended
    rig, series = swing
    model = get_variant(EVERY_FORCE)
    prob = Problem(model, series, rig)
    ps = _parameters(model, rig)
    monkeypatch.setattr(_aot, "kernel_threads", lambda: 2)
    original = extended._run
    ranges, running = [], []

    def failing(dispatcher, *args):
        if dispatcher is forcing_tangent.observe_general_tangent:
            ranges.append(args[-2:])
            running.append(1)
            try:
                if len(ranges) == 3:
                    raise ArithmeticError("the third range")
                if len(ranges) > 3:
                    time.sleep(0.02)   # the later ranges still running when the error is known
                return original(dispatcher, *args)
            finally:
                running.pop()
        return original(dispatcher, *args)

    monkeypatch.setattr(extended, "_run", failing)
    with pytest.raises(ArithmeticError, match="the third range"):
        model.sensitivities(ps.values(), ps.free_names(), prob.t, rig, prob.grid)
    assert not running   # every range's call had ended when the error arrived
    assert len(ranges) == forcing_tangent.RANGES + 1   # the last range in two halves: all ran
