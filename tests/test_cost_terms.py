"""The cost terms against the paper's formulas, integrated independently, and the analytic gradient of F
against finite differences.

The curves are ones the interpolating spline reproduces exactly (a straight segment; a parabola, degree 2,
through points at the knots), so that the closed forms hold for the spline itself; a circle arc is
approximated by 41 knots and compared with its closed forms to the interpolation error. T and A are
integrated with ``scipy.integrate.quad`` over the exact curve from the paper's formulas written out here:
the potential of *every* circle (the cost's lookup may leave out circles beyond twice their inflated radius:
T must lie between the formula without their part and the formula) and the exact clearance.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import quad

from planner_core.optimisation.cost import BETA, STEEPNESS, CostFunction
from planner_core.optimisation.spline import SplineBasis, chord_knots
from planner_core.world.obstacles import World

CIRCLES = np.array([[3.0, 0.9, 0.6], [5.5, -1.2, 1.0], [8.0, 1.6, 0.5], [6.0, 4.5, 0.8], [2.0, -3.0, 0.7]])
BOUNDS = np.array([-2.0, -6.0, 12.0, 6.0])
RR = 0.3
ALPHA = 1.5


def near(got: float, want: float, rel: float = 0.0, abs: float = 0.0) -> bool:  # noqa: A002 - as pytest.approx
    """|got - want| within ``rel`` of ``want`` plus ``abs`` (printed when it is not)."""
    ok = bool(np.abs(got - want) <= rel * np.abs(want) + abs)
    if not ok:
        print(f"got {got!r}, want {want!r}: off by {got - want:.3g}")
    return ok


def within(got: float, interval: tuple[float, float], rel: float) -> bool:
    """``got`` in [lo, hi], widened by ``rel`` of hi (quadrature and sampling error)."""
    lo, hi = interval
    ok = lo - rel * abs(hi) <= got <= hi + rel * abs(hi)
    if not ok:
        print(f"got {got!r}, want within [{lo!r}, {hi!r}]")
    return ok


def _paper_potential(q: np.ndarray, circles: np.ndarray, rr: float, far_only: bool = False) -> float:
    """Sum over circles of beta (1 + tanh(k (r + rr - d) / (r + rr))); ``far_only``: only the circles more
    than twice their inflated radius away (the part the cost's lookup may leave out)."""
    d = np.hypot(q[0] - circles[:, 0], q[1] - circles[:, 1])
    infl = circles[:, 2] + rr
    phi = BETA * (1 + np.tanh(STEEPNESS * (infl - d) / infl))
    return float(np.sum(phi[d > 2 * infl]) if far_only else np.sum(phi))


def _clearance(q: np.ndarray, circles: np.ndarray) -> float:
    return float(np.min(np.hypot(q[0] - circles[:, 0], q[1] - circles[:, 1]) - circles[:, 2]))


def _quad_terms(curve, dcurve, circles: np.ndarray, rr: float, alpha: float, l0: float) -> tuple[float, float]:
    """T and A of the paper (eqs. 1-3 with the cost's normalisation) by adaptive quadrature in t in [0, 1];
    T as an interval: the cost may leave out the far circles' part (at most that part below the formula)."""
    speed = lambda t: float(np.hypot(*dcurve(t)))  # noqa: E731
    kw = {"limit": 400, "epsabs": 0.0, "epsrel": 1e-10}
    T = quad(lambda t: _paper_potential(curve(t), circles, rr) * speed(t), 0, 1, **kw)[0] / l0
    far = quad(lambda t: _paper_potential(curve(t), circles, rr, True) * speed(t), 0, 1, **kw)[0] / l0
    T = (T - far, T)
    length = quad(speed, 0, 1, **kw)[0]
    a = max(alpha, rr)
    A = quad(lambda t: (max(a - _clearance(curve(t), circles), 0.0) / a) ** 2 * speed(t), 0, 1, **kw)[0] / length
    return T, A


def _cost(scale: float, start, goal, alpha: float | None = ALPHA) -> CostFunction:
    world = World(CIRCLES * scale, BOUNDS * scale, RR * scale)
    return CostFunction(world, np.asarray(start, float) * scale, np.asarray(goal, float) * scale,
                        (1.0, 1.0, 1.0, 1.0), None if alpha is None else alpha * scale)


@pytest.mark.parametrize("scale", [0.01, 1.0, 1000.0])
def test_straight_segment(scale: float) -> None:
    s, g = np.array([0.0, 0.0]), np.array([10.0, 1.0])
    cf = _cost(scale, s, g)
    knots = np.linspace(0, 1, 6)
    pts = (s + knots[:, None] * (g - s)) * scale
    terms = cf.terms(SplineBasis.create(knots, 400), pts)
    assert near(terms.L, 0.5, rel=1e-12)  # length = L0
    assert near(terms.R, 0.0, abs=1e-9)  # no curvature
    T, A = _quad_terms(lambda t: s + t * (g - s), lambda t: g - s, CIRCLES, RR, ALPHA, float(np.hypot(*(g - s))))
    assert within(terms.T, T, rel=1e-6)
    assert near(terms.A, A, rel=1e-4) and A > 0


@pytest.mark.parametrize("scale", [0.01, 1.0, 1000.0])
@pytest.mark.parametrize("h", [1.0, 3.0])
def test_parabola(scale: float, h: float) -> None:
    """q(t) = (L0 t, 4 h t (1 - t)): q'' = (0, -8 h), so R = 8 h / L0; its length has a closed form."""
    l0 = 10.0
    curve = lambda t: np.array([l0 * t, 4 * h * t * (1 - t)])  # noqa: E731
    dcurve = lambda t: np.array([l0, 4 * h * (1 - 2 * t)])  # noqa: E731
    cf = _cost(scale, (0.0, 0.0), (l0, 0.0))
    knots = np.linspace(0, 1, 7)
    pts = np.array([curve(t) for t in knots]) * scale
    terms = cf.terms(SplineBasis.create(knots, 400), pts)
    u = 4 * h
    length = (2 * (0.5 * u * np.hypot(l0, u) + 0.5 * l0**2 * np.arcsinh(u / l0))) / (8 * h)  # v = 4h(1 - 2t)
    assert near(terms.R, 8 * h / l0, rel=1e-9)
    assert near(terms.L, 0.5 * length / l0, rel=1e-6)
    T, A = _quad_terms(curve, dcurve, CIRCLES, RR, ALPHA, l0)
    assert within(terms.T, T, rel=1e-6)
    assert near(terms.A, A, rel=1e-4)


@pytest.mark.parametrize("scale", [0.01, 1.0, 1000.0])
def test_circle_arc(scale: float) -> None:
    """Half a circle of radius rho at constant speed: length pi rho, |q''| = rho pi^2 so R = rho pi^2 / L0."""
    rho, c = 4.0, np.array([5.0, 0.0])
    curve = lambda t: c + rho * np.array([-np.cos(np.pi * t), np.sin(np.pi * t)])  # noqa: E731
    dcurve = lambda t: rho * np.pi * np.array([np.sin(np.pi * t), np.cos(np.pi * t)])  # noqa: E731
    l0 = 2 * rho
    cf = _cost(scale, curve(0.0), curve(1.0))
    knots = np.linspace(0, 1, 41)
    pts = np.array([curve(t) for t in knots]) * scale
    terms = cf.terms(SplineBasis.create(knots, 40), pts)
    assert near(terms.L, 0.5 * np.pi * rho / l0, rel=1e-6)
    assert near(terms.R, rho * np.pi**2 / l0, rel=1e-3)  # the spline's q'' converges as h^2
    T, A = _quad_terms(curve, dcurve, CIRCLES, RR, ALPHA, l0)
    assert within(terms.T, T, rel=1e-6)
    assert near(terms.A, A, rel=1e-4) and A > 0


def _wavy(scale: float, n: int, seed: int) -> tuple[SplineBasis, np.ndarray]:
    """Seeds 0-1 pass close to circles (the barrier acts), seed 2 keeps clear of them."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0, 10, n + 2) + rng.uniform(-0.3, 0.3, n + 2)  # samples off the lookup's cell lines
    pts = np.column_stack((x, rng.uniform(-2.5, 2.5, n + 2) if seed < 2 else np.full(n + 2, 2.937)))
    pts[0], pts[-1] = (0.0, 0.0), (10.0, 1.0)
    pts *= scale
    return SplineBasis.create(chord_knots(pts), 30), pts


@pytest.mark.parametrize("scale", [0.01, 1.0, 1000.0])
@pytest.mark.parametrize("alpha,safety", [(ALPHA, "at-least"), (ALPHA, "paper"), (None, "at-least")])
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("weights", [(5.0, 0.1, 0.1, 1.0), (1.0, 0, 0, 0), (0, 1.0, 0, 0), (0, 0, 1.0, 0),
                                     (0, 0, 0, 1.0)])
def test_analytic_gradient_equals_finite_differences(scale: float, alpha: float | None, safety: str,
                                                     seed: int, weights: tuple) -> None:
    """d(F + barrier)/d(knot values) by central differences (step 1e-6 of the scene), every coordinate; each
    term on its own too, so that a small term's gradient is checked at its own size."""
    if alpha is None and weights == (0, 0, 0, 1.0):
        pytest.skip("A is zero without alpha")
    world = World(CIRCLES * scale, BOUNDS * scale, RR * scale)
    basis, pts = _wavy(scale, 4, seed)
    cf = CostFunction(world, pts[0], pts[-1], weights, None if alpha is None else alpha * scale, safety=safety)
    terms, grad = cf.value_and_gradient(basis, pts)

    def f(x: np.ndarray) -> float:
        t = cf.terms(basis, x)
        return t.total + t.barrier

    def central(step: float) -> np.ndarray:
        fd = np.zeros_like(pts)
        for i in range(pts.shape[0]):
            for j in range(2):
                up, down = pts.copy(), pts.copy()
                up[i, j] += step
                down[i, j] -= step
                fd[i, j] = (f(up) - f(down)) / (2 * step)
        return fd

    # The potential's lookup drops circles beyond twice their inflated radius, so F jumps (by less than 1e-3
    # of a circle's potential) where a sample crosses a lookup cell: a difference across a jump grows as 1/step.
    # Coordinates whose differences at two steps disagree crossed one and are not compared.
    fd, fine = central(1e-6 * world.extent), central(1e-7 * world.extent)
    size = float(np.abs(fd).max())
    smooth = np.abs(fd - fine) <= 1e-4 * size
    assert terms.total + terms.barrier == pytest.approx(f(pts), rel=1e-12)
    assert size > 0 and smooth.mean() >= 0.75, smooth
    assert float(np.abs(grad - fd)[smooth].max()) <= 5e-5 * size, (grad, fd, smooth)
