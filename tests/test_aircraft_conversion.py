"""The conversion to the aircraft (paper eqs. 9-10): hand-computed cases and properties of the
frame transforms. Fast: no simulation, no fit."""
from __future__ import annotations

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station import frames
from station.aircraft import combine as cb
from station.aircraft import conversion as cv
from station.aircraft import scenario as sc
from station.aircraft import tensors
from station.aircraft.setup import AddedAir, remove_air
from station.aircraft.swing import estimate
from station.errors import StationError

angles = st.floats(-np.pi, np.pi, allow_nan=False)


def _dcm(psi, theta, phi):
    return frames.dcm_from_euler(psi, theta, phi)


@st.composite
def body_tensor(draw):
    """A physical tensor: principal moments of a body (triangle inequality) in random axes."""
    a = draw(st.floats(1.0, 1e4))
    b = draw(st.floats(1.0, 1e4))
    u = draw(st.floats(1e-3, 1.0 - 1e-3))
    c = abs(a - b) + u * (a + b - abs(a - b))
    c_rot = _dcm(draw(angles), draw(angles), draw(angles))
    return tensors.components(tensors.rotate(c_rot, np.diag([a, b, c])))


# --- hand-computed cases -----------------------------------------------------------------------

def test_parallel_axis_by_hand():
    # 2 kg at d = (1, 2, 0) m: |d|^2 = 5, S = 5*1 - d d^T
    got = tensors.components(tensors.parallel_axis(2.0, np.array([1.0, 2.0, 0.0])))
    # Ixx = m (y^2 + z^2) = 8, Iyy = m (x^2 + z^2) = 2, Izz = m (x^2 + y^2) = 10, Ixy = m x y = 4
    np.testing.assert_allclose(got, [8.0, 2.0, 10.0, 4.0, 0.0, 0.0], atol=1e-12)


def test_tensor_sign_convention():
    t = tensors.tensor([1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    assert t[0, 1] == -0.1 and t[0, 2] == -0.2 and t[1, 2] == -0.3     # products enter negatively


def test_rig_part_removal_cg_by_hand():
    # O at (1, 0, -2) in F_A, no attitude, e = 0.1 m, r = 0.5 m: G_A = (1, 0.1, -1.5);
    # 100 kg suspended, a 10 kg part at O: the aircraft is 90 kg at (100 G - 10 O) / 90
    p = [0.5, 0.1, 0, 0, 0, 0, 0, 0]
    part = cv.MassItem("beam", 10.0, (1.0, 0.0, -2.0))
    m_a, cga = cv.aircraft_cg(p, np.eye(3), (1.0, 0.0, -2.0), 100.0, (part,))
    assert m_a == 90.0
    np.testing.assert_allclose(cga, [1.0, 10.0 / 90.0, (-150.0 + 20.0) / 90.0], atol=1e-14)


def test_rig_part_removal_inertia_by_hand():
    # e = 0, r = 0.5 m, 100 kg with a 10 kg point mass at O: the aircraft's c.g. lies 0.5 * 10/90 m
    # below G, the part 0.5 m above it; both about Y and X: 10 * 0.5^2 + 90 * (0.5/9)^2 = 2.7778
    # (= the reduced mass 9 kg times (0.5 + 0.5/9)^2), nothing about Z, no product
    p = [0.5, 0.0, 1000.0, 1200.0, 5.0, 0, 0, 0]
    part = cv.MassItem("links", 10.0, (0.0, 0.0, 0.0))
    z = cv.right_side(p, np.eye(3), (0.0, 0.0, 0.0), 100.0, (part,))
    reduced = 10.0 * 90.0 / 100.0 * (0.5 + 0.5 / 9.0) ** 2
    assert reduced == pytest.approx(10 * 0.25 + 90 * (0.5 / 9) ** 2, rel=1e-12)
    np.testing.assert_allclose(z, [1000.0 - reduced, 1200.0, 5.0], rtol=1e-12)
    # with the part's own inertia (Iyy 3, Izz 4, Iyz 0.5) subtracted too
    part = cv.MassItem("links", 10.0, (0.0, 0.0, 0.0), (1.0, 3.0, 4.0, 0.0, 0.0, 0.5))
    z = cv.right_side(p, np.eye(3), (0.0, 0.0, 0.0), 100.0, (part,))
    np.testing.assert_allclose(z, [1000.0 - reduced - 3.0, 1200.0 - 4.0, 5.0 - 0.5], rtol=1e-12)


def test_test_weight_combined_by_hand():
    # 1000 kg at the datum with diag(100, 200, 300) and 100 kg at y = 1.1 m: c.g. at y = 0.1 m;
    # about it: Ixx = 100 + 1000 * 0.1^2 + 100 * 1.0^2 = 210, Izz = 410, Iyy unchanged
    both = sc.with_items(sc.Aircraft(1000.0, (0, 0, 0), (100, 200, 300, 0, 0, 0)),
                         (cv.MassItem("weight", 100.0, (0.0, 1.1, 0.0)),))
    assert both.mass == 1100.0
    np.testing.assert_allclose(both.cg, [0.0, 0.1, 0.0], atol=1e-15)
    np.testing.assert_allclose(both.inertia, [210.0, 200.0, 410.0, 0.0, 0.0, 0.0], atol=1e-9)


def test_eq10_pitch_rows():
    """A pure pitch theta: the rows are the paper's eq. (10): Iy_B = Iy_A,
    Iyz_B = Iyz_A cos - Ixy_A sin, Iz_B = Iz_A cos^2 + Ix_A sin^2 + Ixz_A sin 2 theta."""
    th = np.radians(20.0)
    rows = cv.design_rows(sc.attitude_dcm(20.0, 0.0))
    c, s = np.cos(th), np.sin(th)
    #                  Ixx     Iyy  Izz    Ixy  Ixz          Iyz
    expected = np.array([[0,      1,   0,     0,   0,           0],
                         [s * s,  0,   c * c, 0,   2 * s * c,   0],
                         [0,      0,   0,     -s,  0,           c]])
    np.testing.assert_allclose(rows, expected, atol=1e-15)


def test_yaw_puts_roll_into_the_pitch_equation():
    """A yaw psi: Iy_B = Ix_A sin^2 + Iy_A cos^2 - Ixy_A sin 2 psi (the paper's suggestion 3)."""
    ps = np.radians(30.0)
    rows = cv.design_rows(sc.attitude_dcm(0.0, 30.0))
    np.testing.assert_allclose(rows[0], [np.sin(ps) ** 2, np.cos(ps) ** 2, 0, -np.sin(2 * ps), 0, 0], atol=1e-15)


# --- combination and conditioning --------------------------------------------------------------

AIRCRAFT = sc.Aircraft(1916.0, (0.532, 0.025, -0.781), (5368.0, 6929.0, 11159.0, -20.0, 118.0, 10.0))
PARTS = (cv.MassItem("beam", 120.0, (0.5, 0.0, -1.3), (60.0, 5.0, 60.0, 0, 0, 0)),
         cv.MassItem("lower links", 14.0, (0.5, 0.0, -1.25)))
WEIGHT = (cv.MassItem("left wing weight", 50.0, (0.5, -3.0, -0.6)),)
SIGMA = {"r": 1.5e-4, "e": 3e-3, "Iy_B": 2.5, "Iz_B": 2.0, "Iyz_B": 0.4,
         "rho_x_M": 7e-6, "rho_y_M": 1e-5, "rho_z_M": 6e-5}


def _exact_swings(attitudes, items, removed):
    """Swings with the true values of the aircraft hung with `items`, and the hangings that remove
    `removed`; the Cramer-Rao-sized covariance diagonal SIGMA."""
    swings, hangings = [], []
    for p, y in attitudes:
        h = sc.hang(AIRCRAFT, p, y, items, 0.40, 0.025)
        vals = {k: h.swing[k] for k in ("r", "e", "Iy_B", "Iz_B", "Iyz_B")}
        vals.update(rho_x_M=0.0, rho_y_M=0.0, rho_z_M=0.0)
        swings.append(estimate(name=f"{p},{y}", load_condition="B", attachment=f"{p},{y}", mass=h.mass, values=vals,
                               covariance={(n, n): s ** 2 for n, s in SIGMA.items()}, c_nominal=h.c_ab))
        hangings.append(cb.Hanging(h.origin, removed))
    return swings, hangings


def test_rig_parts_and_test_weight_removed_exactly():
    attitudes = [(-5, 0), (0, 0), (5, 0), (0, 45), (0, 90)]
    swings, hangings = _exact_swings(attitudes, PARTS + WEIGHT, PARTS + WEIGHT)
    got = cb.combine(swings, hangings)
    assert got.mass.value == pytest.approx(AIRCRAFT.mass)
    np.testing.assert_allclose([got.cg[k].value for k in "xyz"], AIRCRAFT.cg, atol=1e-9)
    np.testing.assert_allclose([got.inertia[k].value for k in tensors.COMPONENTS], AIRCRAFT.inertia, atol=1e-6)
    assert set(got.conditioning.values()) == {cb.DETERMINED}
    # raw: the rig parts removed, the test weight kept with the aircraft
    raw = cb.combine(swings, [cb.Hanging(h.origin, PARTS) for h in hangings])
    both = sc.with_items(AIRCRAFT, WEIGHT)
    np.testing.assert_allclose([raw.cg[k].value for k in "xyz"], both.cg, atol=1e-9)
    np.testing.assert_allclose([raw.inertia[k].value for k in tensors.COMPONENTS], both.inertia, atol=1e-6)


def test_small_pitch_leaves_ix_poorly_determined():
    swings, hangings = _exact_swings([(-5, 0), (0, 0), (5, 0)], PARTS, PARTS)
    got = cb.combine(swings, hangings)
    assert got.conditioning["Ixx"] == cb.POOR
    assert got.conditioning["Iyy"] == got.conditioning["Izz"] == cb.DETERMINED
    # sigma(Ix) ~ sigma(Iz_B) / sin^2(5 deg): hundreds of times Iz_B's
    assert got.inertia["Ixx"].sigma > 100 * got.inertia["Izz"].sigma


def test_one_attitude_does_not_determine_the_tensor():
    swings, hangings = _exact_swings([(0, 0)], PARTS, PARTS)
    got = cb.combine(swings, hangings)
    assert got.conditioning["Ixx"] == cb.NONE and got.inertia["Ixx"].value is None
    assert got.conditioning["Iyy"] == cb.DETERMINED
    assert got.inertia["Iyy"].value == pytest.approx(AIRCRAFT.inertia[1], abs=1e-6)


def test_sigma_propagates_correlations():
    """A positive r-Iy_B correlation changes Iy_A's sigma: the Jacobian carries it (Iy_A = Iy_B - m_r d^2 ...)."""
    swings, hangings = _exact_swings([(0, 0)], PARTS, PARTS)
    s = swings[0]
    base = cb.combine([s], hangings).inertia["Iyy"].sigma
    cov = s.covariance.copy()
    i, j = cv.SWING_NAMES.index("r"), cv.SWING_NAMES.index("Iy_B")
    cov[i, j] = cov[j, i] = 0.9 * np.sqrt(cov[i, i] * cov[j, j])
    from dataclasses import replace
    corr = cb.combine([replace(s, covariance=cov)], hangings).inertia["Iyy"].sigma
    # dIy_A/dr < 0 (the parts' parallel-axis term grows with r), so a positive correlation cancels
    assert corr < 0.995 * base
    # by hand: var = a^2 s_r^2 + s_I^2 + 2 a rho s_r s_I, a = dIy_A/dr from a central difference
    p = s.vector()
    h = 1e-6
    dp = np.zeros(8)
    dp[i] = h
    a = (cv.right_side(p + dp, np.eye(3), hangings[0].origin, s.mass, PARTS)[0]
         - cv.right_side(p - dp, np.eye(3), hangings[0].origin, s.mass, PARTS)[0]) / (2 * h)
    sr, si = np.sqrt(cov[i, i]), np.sqrt(cov[j, j])
    assert a < 0
    assert corr == pytest.approx(np.sqrt(a * a * sr * sr + si * si + 2 * a * 0.9 * sr * si), rel=1e-5)


def test_added_air_is_an_explicit_step():
    swings, hangings = _exact_swings([(-5, 0), (0, 0), (5, 0), (0, 45), (0, 90)], PARTS, PARTS)
    got = cb.combine(swings, hangings)
    air = AddedAir((10.0, 20.0, 30.0, 0.0, 1.0, 0.0), (1.0, 2.0, 3.0, 0.0, 0.0, 0.0), "handbook")
    less = remove_air(got, air)
    assert less.inertia["Iyy"].value == pytest.approx(got.inertia["Iyy"].value - 20.0)
    assert less.inertia["Iyy"].sigma == pytest.approx(np.hypot(got.inertia["Iyy"].sigma, 2.0))
    assert less.cg == got.cg
    assert got.inertia["Iyy"].value == pytest.approx(AIRCRAFT.inertia[1], abs=1e-6)   # untouched


def test_combine_refuses_mixed_masses():
    swings, hangings = _exact_swings([(0, 0)], PARTS, PARTS)
    from dataclasses import replace
    with pytest.raises(StationError, match="different suspended masses"):
        cb.combine([swings[0], replace(swings[0], mass=swings[0].mass + 1)], hangings * 2)


# --- properties of the frame transforms --------------------------------------------------------

@settings(max_examples=60, deadline=None)
@given(body_tensor(), angles, angles, angles)
def test_rotation_round_trip_and_invariants(comp, psi, theta, phi):
    c = _dcm(psi, theta, phi)
    t = tensors.tensor(comp)
    back = tensors.rotate(c.T, tensors.rotate(c, t))
    np.testing.assert_allclose(back, t, atol=1e-9 * np.abs(t).max())
    np.testing.assert_allclose(tensors.components(t), comp, atol=1e-12 * np.abs(comp).max())
    rot = tensors.rotate(c, t)
    assert np.trace(rot) == pytest.approx(np.trace(t), rel=1e-12)
    np.testing.assert_allclose(np.linalg.eigvalsh(rot), np.linalg.eigvalsh(t), atol=1e-9 * np.abs(t).max())


@settings(max_examples=60, deadline=None)
@given(st.floats(0.01, 1e4), st.lists(st.floats(-10, 10), min_size=3, max_size=3))
def test_parallel_axis_properties(m, d):
    s = tensors.parallel_axis(m, np.array(d))
    assert np.linalg.eigvalsh(s).min() >= -1e-9 * max(1.0, np.abs(s).max())     # positive semidefinite
    assert np.trace(s) == pytest.approx(2 * m * float(np.dot(d, d)), rel=1e-12, abs=1e-12)
    np.testing.assert_allclose(s @ np.array(d), 0.0, atol=1e-9 * max(1.0, np.abs(s).max()))   # d is its null axis


@settings(max_examples=40, deadline=None)
@given(body_tensor(), st.floats(-60, 60), st.floats(-180, 180),
       st.lists(st.floats(-3, 3), min_size=3, max_size=3), st.floats(1.0, 300.0))
def test_conversion_inverts_the_hanging(comp, pitch, yaw, part_cg, part_mass):
    """predicted_swing (the aircraft hung) and the conversion's equations (eq. 9) agree for any
    attitude and part: A x = z, and the aircraft's c.g. comes back."""
    ac = sc.Aircraft(1000.0, (0.3, -0.1, -0.5), tuple(comp))
    part = (cv.MassItem("part", part_mass, tuple(part_cg), (2.0, 3.0, 4.0, 0.1, 0.2, 0.3)),)
    h = sc.hang(ac, pitch, yaw, part, 0.4, 0.02)
    assert abs(h.swing["x_G"]) < 1e-9
    p = [h.swing["r"], h.swing["e"], h.swing["Iy_B"], h.swing["Iz_B"], h.swing["Iyz_B"], 0, 0, 0]
    z = cv.right_side(p, h.c_ab, h.origin, h.mass, part)
    scale = max(1.0, float(np.abs(comp).max()))
    np.testing.assert_allclose(cv.design_rows(h.c_ab) @ np.asarray(comp), z, atol=1e-8 * scale)
    m_a, cga = cv.aircraft_cg(p, h.c_ab, h.origin, h.mass, part)
    assert m_a == pytest.approx(1000.0)
    np.testing.assert_allclose(cga, ac.cg, atol=1e-10)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(-0.2, 0.2), min_size=3, max_size=3))
def test_rotation_vector_inverts_small_rotation(rho):
    c = frames.small_rotation(np.array(rho))
    np.testing.assert_allclose(sc._rotation_vector(c), rho, atol=1e-12)


@settings(max_examples=40, deadline=None)
@given(angles, st.floats(-1.5, 1.5), angles)
def test_attitude_of_the_nominal_and_rho(psi, theta, phi):
    """cv.attitude with rho = 0 is the nominal C_MB, and its Euler angles come back."""
    c = _dcm(psi, theta, phi)
    np.testing.assert_allclose(cv.attitude(np.zeros(8), c), c, atol=1e-15)
    got = np.radians(cv.attitude_deg(c))
    np.testing.assert_allclose(frames.dcm_from_euler(*got), c, atol=1e-9)
