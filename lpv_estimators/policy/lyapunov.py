"""Lyapunov constraint objects: the one home of the stability LMI.

A linear system ``xi_dot = -A (xi - xi*)`` is certified by the quadratic
Lyapunov function ``V(xi) = (xi - xi*)^T P (xi - xi*)`` when

    A^T P + P A >= eps P                                   (*)

(``V`` then decays at least as ``exp(-eps t)``). With ``P = R^T R``
(Cholesky) and the similar matrix ``N = R A R^{-1}``, (*) is exactly
``N + N^T >= eps I``: the *whitened* identity form. So one object, holding
``R``, gives for any ``P``

* the margin: ``lambda_min(N + N^T)``, the smallest generalized eigenvalue of
  ``(A^T P + P A, P)`` (an exact eigenvalue check),
* the cutting plane of a unit whitened direction ``u``:
  ``2 u^T N u = 2 (R^T u)^T A (R^{-1} u) >= eps``, linear in ``A``,
* the repair: raise the eigenvalues of ``N + N^T`` to ``eps`` and map back.

``P = I`` is the paper's form ``A + A^T >= eps I``. The same ``P`` serves
the inverse problem: ``A^T P + P A > 0`` iff ``B^T P + P B > 0`` for
``B = A^{-1}`` (multiply by ``B^T`` and ``B``), so every constrained M-step
asks the same object.
"""

import numpy as np

__all__ = [
    "LyapunovConstraint", "ROUNDING", "StabilityRepairError", "check_certificate",
    "lyapunov_value",
    "lyapunov_whitening",
    "make_symmetric_part_definite", "symmetric_margin", "whitened_margins",
]


#: a margin below ``ROUNDING |N + N^T|`` (whitened) is rounding, not a certificate
ROUNDING = 1e-12


class StabilityRepairError(RuntimeError):
    """Raised when the eigenvalue repair cannot certify a matrix."""


def symmetric_margin(M):
    """Smallest eigenvalue of ``M + M^T`` for each matrix in a stack."""
    M = np.asarray(M, dtype=float)
    return np.linalg.eigvalsh(M + np.swapaxes(M, -1, -2))[..., 0]


def lyapunov_whitening(P):
    """``R`` with ``P = R^T R`` (upper triangular) and ``R^{-1}``, for a symmetric ``P``.

    ``N = R M R^{-1}`` turns ``M^T P + P M >= e P`` into ``N + N^T >= e I``.
    Raises ``numpy.linalg.LinAlgError`` if ``P`` is not positive definite.
    """
    R = np.linalg.cholesky(0.5 * (P + P.T)).T
    return R, np.linalg.inv(R)


def lyapunov_value(d, P):
    """``V = d^T P d`` of every row ``d`` (offsets from the attractor): the one home of V.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators.policy.lyapunov import lyapunov_value
    >>> lyapunov_value(np.array([[1.0, 2.0]]), np.diag([1.0, 3.0]))
    array([13.])
    """
    return np.einsum("ij,jk,ik->i", d, P, d)


def check_certificate(A, P, eps, *, time_scale=1.0, where="policy", form=None):
    """The one certificate check, of a fit and of a policy read from a file.

    ``A_c^T P + P A_c >= (eps / time_scale) P`` for every ``c``, computed as
    the estimators compute it (:meth:`LyapunovConstraint.margin`, times
    ``time_scale``), exactly, with a margin above rounding: more than
    :data:`ROUNDING` of the largest eigenvalue of the whitened ``N + N^T``.
    Nothing is repaired.

    Parameters
    ----------
    A : ndarray of shape (C, n, n)
    P : ndarray of shape (n, n) or None
        None: the identity (the paper's form).
    eps : float
    time_scale : float
    where, form : str
        How the error names the matrices and the inequality.

    Returns
    -------
    float
        The dimensionless margin.
    """
    n = A.shape[-1]
    P = np.eye(n) if P is None else P
    margin = float(LyapunovConstraint(P).margin(A).min()) * time_scale
    scale = float(np.max(np.abs(whitened_margins(A, P)))) * time_scale
    if not (margin >= eps and margin > ROUNDING * scale):
        form = form or f"A_c^T P + P A_c >= eps P with P = {where}['lyapunov_matrix']"
        scaled = "" if time_scale == 1.0 else f" (time_scale {time_scale:.6g})"
        raise ValueError(
            f"{where}['A'] violates the stability certificate {form}: margin {margin:.6g}"
            f"{scaled} < eps = {eps:.6g}. Policies are verified, not repaired.")
    return margin


def whitened_margins(A, P):
    """Eigenvalues of ``N_c + N_c^T``, ``N_c = R A_c R^{-1}`` with ``P = R^T R``.

    Their minimum over ``c`` is the smallest generalized eigenvalue of
    ``(A_c^T P + P A_c, P)``: ``A_c^T P + P A_c >= e P`` iff every eigenvalue
    is ``>= e``. Shape (C, n), ascending per component.
    """
    R, R_inv = lyapunov_whitening(np.asarray(P, dtype=float))
    N = R @ A @ R_inv
    return np.linalg.eigvalsh(N + np.swapaxes(N, -1, -2))


def make_symmetric_part_definite(M, eps):
    """Return ``M`` with the eigenvalues of ``M + M^T`` raised to at least ``eps``.

    The antisymmetric part of ``M`` is unchanged. A tiny relative cushion makes
    the certificate survive floating-point rounding.

    Returns
    -------
    M_repaired : ndarray of shape (n, n)
    shift : float
        Largest eigenvalue increase that was applied (0 if none).
    """
    target = eps * (1.0 + 1e-9) + 1e-15
    M = np.array(M, dtype=float)
    shift = 0.0
    for _ in range(5):
        S = M + M.T
        w, V = np.linalg.eigh(S)
        if w[0] >= eps:
            return M, shift
        shift = max(shift, target - w[0])
        S_new = (V * np.maximum(w, target)) @ V.T
        M = M + 0.5 * (S_new - S)
        target = target + eps * 1e-6 + 1e-14
    raise StabilityRepairError("Could not certify M + M^T >= eps I after repair.")


class LyapunovConstraint:
    """The LMI ``M^T P + P M >= eps P`` on ``n x n`` matrices ``M``.

    Parameters
    ----------
    P : ndarray of shape (n, n) or int
        Symmetric positive definite Lyapunov matrix; an int ``n`` gives the
        identity form ``M + M^T >= eps I`` of that size.

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators.policy.lyapunov import LyapunovConstraint
    >>> A = np.array([[1.0, -4.0], [0.0, 1.0]])   # A + A^T is indefinite
    >>> float(LyapunovConstraint(2).margin(A)) < 0
    True
    >>> P = np.array([[1.0, 0.0], [0.0, 16.0]])
    >>> float(LyapunovConstraint(P).margin(A)) > 0    # yet V = x^T P x decreases
    True
    """

    def __init__(self, P):
        if isinstance(P, (int, np.integer)):
            self.n = int(P)
            self.matrix = np.eye(self.n)
            self._R = self._R_inv = None
            return
        P = np.asarray(P, dtype=float)
        if P.ndim != 2 or P.shape[0] != P.shape[1] or not np.all(np.isfinite(P)):
            raise ValueError(f"P must be a finite square matrix, got shape {P.shape}.")
        P = 0.5 * (P + P.T)
        try:
            R, R_inv = lyapunov_whitening(P)  # P = R^T R
        except np.linalg.LinAlgError:
            raise ValueError("P must be symmetric positive definite.") from None
        self.n = P.shape[0]
        self.matrix = P
        self._R, self._R_inv = R, R_inv

    @property
    def is_identity(self):
        """True for the paper's form ``M + M^T >= eps I``."""
        return self._R is None

    def whiten(self, M):
        """``R M R^{-1}`` for a matrix or a stack of matrices."""
        M = np.asarray(M, dtype=float)
        return M if self._R is None else self._R @ M @ self._R_inv

    def unwhiten(self, N):
        """Inverse of :meth:`whiten`."""
        N = np.asarray(N, dtype=float)
        return N if self._R is None else self._R_inv @ N @ self._R

    def margin(self, M):
        """Smallest generalized eigenvalue of ``(M^T P + P M, P)`` (per matrix)."""
        return symmetric_margin(self.whiten(M))

    def eigh(self, M):
        """Eigenvalues (ascending) and unit whitened eigenvectors of ``N + N^T``."""
        N = self.whiten(M)
        return np.linalg.eigh(N + np.swapaxes(N, -1, -2))

    def cut_rows(self, U):
        """Rows ``g`` with ``g . vec(M) = 2 u^T N u`` for unit whitened ``u`` (rows of U).

        ``vec`` is row-major; the cut of ``u`` is ``g . vec(M) >= eps``.
        """
        U = np.atleast_2d(np.asarray(U, dtype=float))
        left, right = (U, U) if self._R is None else (U @ self._R, U @ self._R_inv.T)
        n = self.n
        return 2.0 * (left[:, :, None] * right[:, None, :]).reshape(len(U), n * n)

    def repair(self, M, eps):
        """The nearest (in the whitened metric) ``M`` with margin ``>= eps``.

        Returns
        -------
        M_repaired : ndarray of shape (n, n)
        shift : float
            Largest eigenvalue increase applied in the whitened form.
        """
        N, shift = make_symmetric_part_definite(self.whiten(M), eps)
        if shift == 0.0:
            return np.array(M, dtype=float), 0.0
        M_new = self.unwhiten(N)
        if self.margin(M_new) >= eps:
            return M_new, shift
        # rounding in the back-transform: repair once more with a cushion
        N, extra = make_symmetric_part_definite(self.whiten(M_new), eps * (1 + 1e-7))
        M_new = self.unwhiten(N)
        if not self.margin(M_new) >= eps:
            raise StabilityRepairError("Could not certify M^T P + P M >= eps P.")
        return M_new, shift + extra

    def certify(self, A, eps):
        """Repair every matrix of a stack; returns ``(A, margin)`` with margin >= eps."""
        A = np.array([self.repair(M, eps)[0] for M in np.asarray(A, dtype=float)])
        margin = float(self.margin(A).min()) if len(A) else float("inf")
        if not margin >= eps:  # also catches NaN
            raise StabilityRepairError("Stability certificate failed.")
        return A, margin

    def certify_beyond_rounding(self, A, eps):
        """:meth:`certify`, with a margin above the rounding of its own check.

        The rounding of a computed margin grows with ``s = max |eig(N + N^T)|``
        (whitened), so a margin below ``ROUNDING s`` certifies nothing, and the
        policy file's reader rejects it. That happens only to a stiff stack
        (``s`` above ``1e12 eps``: local systems the data do not determine,
        e.g. a component of a few collinear samples); it is then repaired once
        more, to a margin of ``3 ROUNDING s``. Elsewhere the result is
        :meth:`certify`'s, unchanged.
        """
        A, margin = self.certify(A, eps)
        if not len(A):
            return A, margin
        N = self.whiten(A)
        spread = float(np.max(np.abs(np.linalg.eigvalsh(N + np.swapaxes(N, -1, -2)))))
        if margin > 2.0 * ROUNDING * spread:
            return A, margin
        return self.certify(A, max(eps, 3.0 * ROUNDING * spread))
