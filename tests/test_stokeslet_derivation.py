"""Independent symbolic re-derivation of the regularized Stokeslet/rotlet kernels (sympy).

The Stokeslet part is checked as a solution of μΔu − ∇p + gψ_ε = 0, ∇·u = 0; the rotlet part is
derived from the Laplace problem Δφ = ψ_ε (u = ½ φ'(r)/r (m × r), Cortez, Fauci & Medovikov 2005);
w is taken as ½∇×u symbolically. The numba kernel must agree with the symbolic result to 1e−12.
"""
import numpy as np
import pytest

sp = pytest.importorskip("sympy")

from ibsolver.fluids.stokeslet import velocities_at  # noqa: E402

x, y, z = sp.symbols("x y z", real=True)
e, s = sp.symbols("epsilon s", positive=True)
g = sp.Matrix(sp.symbols("g1:4", real=True))
m = sp.Matrix(sp.symbols("m1:4", real=True))
r = sp.Matrix([x, y, z])
r2 = x ** 2 + y ** 2 + z ** 2
R = sp.sqrt(r2 + e ** 2)
psi = 15 * e ** 4 / (8 * sp.pi * R ** 7)


def lap(f):
    return sp.diff(f, x, 2) + sp.diff(f, y, 2) + sp.diff(f, z, 2)


def grad(f):
    return sp.Matrix([sp.diff(f, v) for v in (x, y, z)])


def curl(F):
    return sp.Matrix([sp.diff(F[2], y) - sp.diff(F[1], z),
                      sp.diff(F[0], z) - sp.diff(F[2], x),
                      sp.diff(F[1], x) - sp.diff(F[0], y)])


def div(F):
    return sp.diff(F[0], x) + sp.diff(F[1], y) + sp.diff(F[2], z)


# Stokeslet (μ = 1) and its regularized pressure
H1 = (r2 + 2 * e ** 2) / (8 * sp.pi * R ** 3)
H2 = 1 / (8 * sp.pi * R ** 3)
u_g = H1 * g + H2 * (g.dot(r)) * r
p_g = g.dot(r) * (2 * r2 + 5 * e ** 2) / (8 * sp.pi * R ** 5)

# Rotlet from the Laplace problem: r² φ'(r) = ∫_0^r ψ(s) s² ds
rr = sp.symbols("rr", positive=True)
dphi = sp.integrate((psi.subs({x: s, y: 0, z: 0})) * s ** 2, (s, 0, rr)) / rr ** 2
Qsym = sp.simplify(dphi / rr).subs(rr, sp.sqrt(r2))
u_m = sp.Rational(1, 2) * Qsym * m.cross(r)

POINTS = [(sp.Rational(3, 7), sp.Rational(-2, 5), sp.Rational(1, 3), sp.Rational(1, 4)),
          (sp.Rational(-1, 9), sp.Rational(5, 4), sp.Rational(2, 3), sp.Rational(3, 5)),
          (sp.Rational(1, 50), sp.Rational(-1, 40), sp.Rational(1, 30), sp.Rational(1, 10))]
VALS = {**dict(zip(g, [sp.Rational(2, 3), sp.Rational(-1, 2), sp.Rational(5, 7)])),
        **dict(zip(m, [sp.Rational(-3, 4), sp.Rational(1, 5), sp.Rational(4, 9)]))}


def at(expr, pt):
    sub = {x: pt[0], y: pt[1], z: pt[2], e: pt[3], **VALS}
    return sp.N(expr.subs(sub), 40)


@pytest.mark.parametrize("pt", POINTS)
def test_stokeslet_solves_regularized_stokes(pt):
    res = lap(u_g) - grad(p_g) + g * psi
    scale = abs(at(psi * g.norm(), pt))
    for c in range(3):
        assert abs(at(res[c], pt)) < 1e-30 * scale
    assert abs(at(div(u_g), pt)) < 1e-30 * scale


@pytest.mark.parametrize("pt", POINTS)
def test_rotlet_solves_torque_problem(pt):
    res = lap(u_m) + sp.Rational(1, 2) * curl(m * psi)
    scale = abs(at(psi * m.norm(), pt)) / abs(pt[3])
    for c in range(3):
        assert abs(at(res[c], pt)) < 1e-30 * scale
    assert abs(at(div(u_m), pt)) < 1e-30 * scale


def test_kernel_matches_symbolic_derivation():
    """u from the derivation, w = ½∇×u symbolically, vs the numba kernel at random points."""
    u = u_g + u_m
    w = sp.Rational(1, 2) * curl(u)
    f = sp.lambdify((x, y, z, e, *g, *m), [*u, *w], "numpy")
    rng = np.random.default_rng(7)
    for _ in range(20):
        t = rng.uniform(-1, 1, 3)
        X = rng.uniform(-1, 1, 3)
        G = rng.normal(size=3)
        M = rng.normal(size=3)
        eps = rng.uniform(0.05, 0.5)
        ref = np.array(f(*(t - X), eps, *G, *M), dtype=float)
        U, W = velocities_at(t[None], X[None], G[None], M[None], eps, 1.0)
        got = np.concatenate([U[0], W[0]])
        err = np.abs(got - ref).max() / np.abs(ref).max()
        assert err < 1e-12, f"kernel vs sympy: {err:.2e} at eps={eps:.3f}"
