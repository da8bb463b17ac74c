"""The exact least squares over one 2 x 2 Lyapunov LMI, in closed form.

For a 2 x 2 block ``M`` the LMI ``M^T P + P M >= eps P`` reads, with
``N = R M R^{-1}`` (``P = R^T R``), ``X = sym(N) - eps / 2 I >= 0``: the
three entries ``x = (X_00, X_01, X_11)`` lie in the cone ``x_0, x_2 >= 0``,
``x_0 x_2 >= x_1^2`` (a second-order cone), and the skew part of ``N`` is
free. Minimizing a positive definite quadratic over the skew part leaves

    minimize 0.5 x^T Q x + c^T x   subject to   x in that cone,

whose optimum, when the unconstrained one is outside the cone, is either the
apex ``x = 0`` (when ``c`` lies in the dual cone) or a boundary point with
``Q x + c = nu J x`` for some ``nu >= 0``, where ``x^T J x = x_0 x_2 - x_1^2``.
Such an ``x`` is ``-(Q - nu J)^{-1} c``, and ``x^T J x = 0`` is a quartic
equation in ``nu`` (diagonalize ``J`` in the metric of ``Q``). Every real root
gives a candidate; the one on the cone's boundary with ``nu >= 0`` satisfies
the KKT conditions and is the optimum. No iterations, so a forward M-step in
2-D costs microseconds rather than a QP solver's set-up.
"""

import numpy as np

__all__ = ["solve_2x2_blocks"]

# x = (X_00, X_01, X_11, skew) -> vec(N) - eps / 2 vec(I), row-major
_BASIS = np.array([[1.0, 0.0, 0.0, 0.0], [0.0, 1.0, 0.0, 1.0], [0.0, 1.0, 0.0, -1.0],
                   [0.0, 0.0, 1.0, 0.0]])
_J = np.array([[0.0, 0.0, 0.5], [0.0, -1.0, 0.0], [0.5, 0.0, 0.0]])  # x^T J x = det X
_TOL = 1e-9  # relative infeasibility below which the unconstrained optimum is kept
# relative infeasibility of a root's candidate: roots next to the pole of
# (Q - nu J)^-1 carry rounding of about sqrt(machine eps) (measured on LASA:
# 2e-12 of |X|^2); the certificate repairs what remains
_ROOT_TOL = 1e-6


def solve_2x2_blocks(H, q, starts, eps, constraint):
    """Minimize ``0.5 z^T H z + q^T z`` over independent 2 x 2 blocks under their LMI.

    Parameters
    ----------
    H : ndarray of shape (4 K, 4 K)
        Symmetric positive definite and block diagonal: block ``k`` is
        ``z[starts[k]:starts[k] + 4]``, and the blocks cover ``z``.
    q : ndarray of shape (4 K,)
    starts : list of int
    eps : float
        Margin of the LMI ``M^T P + P M >= eps P``.
    constraint : LyapunovConstraint
        Of size 2.

    Returns
    -------
    ndarray of shape (4 K,) or None
        The minimizer; None when a block's candidate fails its KKT check
        (rounding in a degenerate problem) or a block's reduced Hessian is
        not positive definite: the caller solves it another way.
    """
    if constraint.is_identity:
        T_inv = np.eye(4)
    else:
        T_inv = np.kron(constraint._R_inv, constraint._R.T)  # vec(M) = T_inv vec(N)
    G = T_inv @ _BASIS
    offset = T_inv @ (0.5 * eps * np.eye(2).ravel())
    idx = np.asarray(starts)[:, None] + np.arange(4)
    H_k = H[idx[:, :, None], idx[:, None, :]]  # (K, 4, 4)
    Q4 = G.T @ H_k @ G
    c4 = (G.T @ (H_k @ offset + q[idx])[..., None])[..., 0]
    # the skew coordinate minimized out: a Schur complement
    k = Q4[:, :3, 3] / Q4[:, 3, 3, None]
    Q = Q4[:, :3, :3] - k[:, :, None] * Q4[:, None, 3, :3]
    c = c4[:, :3] - k * c4[:, 3, None]
    try:
        x = _cone_least_squares(0.5 * (Q + np.swapaxes(Q, 1, 2)), c)
    except np.linalg.LinAlgError:  # H only semidefinite (a block the data do not determine)
        return None
    if x is None:
        return None
    skew = -(c4[:, 3] + np.sum(Q4[:, 3, :3] * x, axis=1)) / Q4[:, 3, 3]
    z = np.empty_like(q)
    z[idx] = np.concatenate([x, skew[:, None]], axis=1) @ G.T + offset
    return z


def _in_cone(x, tol):
    """``X = [[x_0, x_1], [x_1, x_2]] >= 0`` up to ``tol`` relative to ``|X|``, along axis 0."""
    size = x[0] ** 2 + x[2] ** 2 + 2.0 * x[1] ** 2
    return ((x[0] + x[2] >= 0) & (np.minimum(x[0], x[2]) >= -tol * np.sqrt(size))
            & (x[0] * x[2] - x[1] ** 2 >= -tol * size))


def _cone_least_squares(Q, c):
    """``argmin 0.5 x^T Q x + c^T x`` over ``x_0, x_2 >= 0, x_0 x_2 >= x_1^2``, per problem.

    ``Q`` has shape (K, 3, 3), ``c`` (K, 3); None if a problem has no candidate
    that passes its check.
    """
    x = -np.linalg.solve(Q, c[..., None])[..., 0]
    done = _in_cone(x.T, _TOL)
    # the apex: c in the dual cone {[[c0, c1 / 2], [c1 / 2, c2]] >= 0}
    apex = ~done & (c[:, 0] >= 0) & (c[:, 2] >= 0) & (c[:, 0] * c[:, 2] >= 0.25 * c[:, 1] ** 2)
    x[apex] = 0.0
    rest = ~(done | apex)
    if not np.any(rest):
        return x
    L_inv = np.linalg.inv(np.linalg.cholesky(Q[rest]))
    d, U = np.linalg.eigh(L_inv @ _J @ np.swapaxes(L_inv, 1, 2))
    c_hat = (np.swapaxes(U, 1, 2) @ (L_inv @ c[rest][..., None]))[..., 0]
    back = -np.swapaxes(L_inv, 1, 2) @ U  # x(nu) = back (c_hat / (1 - nu d))
    # x(nu)^T J x(nu) = sum_j d_j c_hat_j^2 / (1 - nu d_j)^2 = 0, times prod_j (1 - nu d_j)^2:
    # prod_{i != j} (1 - nu d_i)^2 = (1 - s nu + p nu^2)^2 with s, p the other two's sum, product
    s = d.sum(axis=1, keepdims=True) - d
    p = d.prod(axis=1, keepdims=True) / np.where(d != 0, d, 1.0)
    coef = np.stack([p ** 2, -2 * s * p, s ** 2 + 2 * p, -2 * s, np.ones_like(s)], axis=2)
    poly = np.sum((d * c_hat ** 2)[:, :, None] * coef, axis=1)  # (K', 5), highest power first
    nu = _quartic_roots(poly)  # (K', 4), NaN where there is no real root
    nu = np.where(nu >= 0, nu, np.nan)
    with np.errstate(divide="ignore", invalid="ignore"):
        cand = back @ (c_hat[:, :, None] / (1.0 - d[:, :, None] * nu[:, None, :]))  # (K', 3, 4)
        ok = np.all(np.isfinite(cand), axis=1) & _in_cone(np.moveaxis(cand, 1, 0), _ROOT_TOL)
    if not np.all(np.any(ok, axis=1)):
        return None
    Qr, cr = Q[rest], c[rest]
    values = 0.5 * np.sum(cand * (Qr @ cand), axis=1) + np.sum(cr[:, :, None] * cand, axis=1)
    best = np.argmin(np.where(ok, values, np.inf), axis=1)
    x[rest] = np.take_along_axis(cand, best[:, None, None], axis=2)[..., 0]
    return x


def _quartic_roots(poly):
    """Real roots of quartics (rows of ``poly``, highest power first); NaN fills the rest."""
    out = np.full((len(poly), 4), np.nan)
    lead = poly[:, 0]
    regular = np.abs(lead) > 1e-12 * np.abs(poly).max(axis=1)
    if np.any(regular):
        companion = np.zeros((int(regular.sum()), 4, 4))
        companion[:, 0, :] = -poly[regular, 1:] / lead[regular, None]
        companion[:, [1, 2, 3], [0, 1, 2]] = 1.0
        roots = np.linalg.eigvals(companion)
        real = np.abs(roots.imag) <= 1e-7 * np.maximum(1.0, np.abs(roots.real))
        out[regular] = np.where(real, roots.real, np.nan)
    for row in np.flatnonzero(~regular):  # a lower degree: np.roots trims the zeros
        roots = np.roots(poly[row])
        roots = roots.real[np.abs(roots.imag) <= 1e-7 * np.maximum(1.0, np.abs(roots.real))]
        out[row, :len(roots)] = roots
    return out
