"""Spline basis and cost terms: linear in the knots, independent of units and sampling density."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.interpolate import CubicSpline

from planner_core.optimisation.cost import CostFunction
from planner_core.optimisation.spline import SplineBasis, chord_knots, dense_polyline, reseed_equal_arc
from planner_core.world.obstacles import World


def test_basis_reproduces_scipy_cubic_spline():
    pts = np.array([[0, 0], [1, 2], [3, 3], [4, 1], [6, 0.5]], dtype=float)
    knots = chord_knots(pts)
    basis = SplineBasis.create(knots, 9)
    ref = CubicSpline(knots, pts, bc_type="not-a-knot")
    np.testing.assert_allclose(basis.b0 @ pts, ref(basis.t), atol=1e-12)
    np.testing.assert_allclose(basis.b1 @ pts, ref(basis.t, 1), atol=1e-10)
    np.testing.assert_allclose(basis.b2 @ pts, ref(basis.t, 2), atol=1e-8)
    assert basis.weights.sum() == pytest.approx(1.0)


@pytest.mark.parametrize("scale", [0.01, 1.0, 1e5])
def test_closed_form_basis_equals_scipy_cubic_spline_to_rounding(scale):
    """The closed-form bases against scipy's CubicSpline (the oracle) for every knot count the optimiser uses:
    value, first and second derivative, relative to the spline's own size, at scales 0.01 to 1e5."""
    rng = np.random.default_rng(7)
    for m in range(3, 41):
        pts = rng.normal(size=(m, 2)).cumsum(axis=0) * scale
        knots = chord_knots(pts)
        basis = SplineBasis.create(knots, rng.integers(4, 12, size=m - 1))
        ref = CubicSpline(knots, pts, bc_type="not-a-knot" if m >= 4 else "natural")
        for k, b in enumerate((basis.b0, basis.b1, basis.b2)):
            want = ref(basis.t, k)
            assert np.abs(b @ pts - want).max() <= 1e-11 * np.abs(want).max(), (m, k)


def test_dense_polyline_equals_the_scipy_construction():
    """The dense polyline against the same construction on scipy's CubicSpline (fine sampling, arc-length
    inversion, evaluation): equal to rounding relative to the curve's extent."""
    rng = np.random.default_rng(3)
    for m in (3, 4, 9, 25):
        pts = rng.normal(size=(m, 2)).cumsum(axis=0) * 50.0
        knots = chord_knots(pts)
        spline = CubicSpline(knots, pts, bc_type="not-a-knot" if m >= 4 else "natural")
        t_fine = np.linspace(0.0, 1.0, 64 * m)
        fine = spline(t_fine)
        arc = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(fine, axis=0).T))])
        n = int(np.clip(np.ceil(arc[-1] / 2.0), m, 20000))
        want = spline(np.interp(np.linspace(0.0, arc[-1], n + 1), arc, t_fine))
        got = dense_polyline(pts, knots, 2.0)
        assert got.shape == want.shape
        assert np.abs(got - want).max() <= 1e-9 * np.ptp(pts, axis=0).max()
        np.testing.assert_array_equal(got[[0, -1]], pts[[0, -1]])


def test_reseed_cuts_equal_arc_lengths():
    curve = np.column_stack((np.linspace(0, 10, 1001), np.zeros(1001)))
    via = reseed_equal_arc(curve, 4)
    np.testing.assert_allclose(via[:, 0], [2, 4, 6, 8])


def test_dense_polyline_interpolates_its_points():
    pts = np.array([[0, 0], [1, 2], [3, 3], [4, 1]], dtype=float)
    poly = dense_polyline(pts, chord_knots(pts), 0.05)
    assert np.allclose(poly[0], pts[0]) and np.allclose(poly[-1], pts[-1])
    steps = np.hypot(*np.diff(poly, axis=0).T)
    assert steps.max() < 0.1


def _terms(scale: float, per_piece: int, alpha: float | None = 3.0):
    circles = np.array([[5, 1, 1.0], [9, -1, 1.5], [12, 2, 0.7]]) * scale
    w = World(circles, np.array([0, -6, 16, 6]) * scale, 0.3 * scale)
    pts = np.array([[1, 0], [4, -1.5], [8, 1.5], [11, 0], [15, 0]]) * scale
    cf = CostFunction(w, pts[0], pts[-1], (1.0, 1.0, 1.0, 1.0), None if alpha is None else alpha * scale)
    return cf.terms(SplineBasis.create(chord_knots(pts), per_piece), pts)


def test_terms_do_not_depend_on_units():
    a, b, c = _terms(1.0, 40), _terms(1000.0, 40), _terms(0.01, 40)
    for name in ("T", "R", "L", "A", "total"):
        assert getattr(b, name) == pytest.approx(getattr(a, name), rel=1e-9)
        assert getattr(c, name) == pytest.approx(getattr(a, name), rel=1e-9)


def test_terms_do_not_depend_on_sampling_density():
    coarse, fine = _terms(1.0, 40), _terms(1.0, 400)
    for name in ("T", "R", "L", "A"):
        assert getattr(coarse, name) == pytest.approx(getattr(fine, name), rel=2e-3)


def test_safety_term_is_zero_without_alpha_and_positive_with_it():
    assert _terms(1.0, 40, alpha=None).A == 0.0
    assert _terms(1.0, 40, alpha=3.0).A > 0.0


def test_potential_grows_towards_obstacles():
    w = World(np.array([[0.0, 0.0, 1.0]]), (-10, -10, 10, 10), 0.2)
    cf = CostFunction(w, np.array([-5.0, 0]), np.array([5.0, 0]), (1, 1, 1, 1))
    phi, clear = cf.potential(np.array([[0.0, 0.5], [0.0, 1.2], [0.0, 2.0], [0.0, 5.0]]))
    assert (np.diff(phi) < 0).all()
    # Exact up to the lookup's margin; beyond it, the margin: nothing is closer than that.
    np.testing.assert_allclose(clear, np.minimum([-0.5, 0.2, 1.0, 4.0], cf.margin))
    assert cf.margin == pytest.approx(4 * 0.2)
