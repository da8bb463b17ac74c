"""Gaussian log-densities and mixture activations shared by every model."""

import numpy as np

__all__ = [
    "cholesky_log_det", "cholesky_precisions", "log_gaussian", "logsumexp_rows",
    "normalized_rows",
    "row_chunks", "row_sq_norms", "small_matmul",
]


def cholesky_precisions(covariances):
    """Cholesky factors of the precision matrices, like scikit-learn's GMM.

    Returns ``U`` with ``U @ U.T = inv(Sigma)`` for each covariance in the
    stack; raises ``ValueError`` on a covariance that is not positive definite.
    """
    covariances = np.asarray(covariances, dtype=float)
    n = covariances.shape[-1]
    try:  # the whole stack at once (the same LAPACK calls per matrix)
        chol = np.linalg.cholesky(covariances)
    except np.linalg.LinAlgError:
        raise ValueError(
            "A covariance matrix is not positive definite; increase reg_covar."
        ) from None
    return np.swapaxes(np.linalg.solve(chol, np.broadcast_to(np.eye(n), chol.shape)), -1, -2)


def cholesky_log_det(precisions_chol):
    """``log det U_c`` of each Cholesky factor of a precision (half the log-det of
    ``Sigma_c^{-1}``), shape (n_components,)."""
    return np.sum(np.log(np.diagonal(precisions_chol, axis1=1, axis2=2)), axis=1)


def log_gaussian(X, means, precisions_chol):
    """Log-density of each row of ``X`` under each Gaussian.

    Parameters
    ----------
    X : ndarray of shape (n_samples, n) or (n_components, n_samples, n)
        Points; a 3-D array gives component-specific points (residuals).
    means : ndarray of shape (n_components, n)
    precisions_chol : ndarray of shape (n_components, n, n)

    Returns
    -------
    ndarray of shape (n_samples, n_components)
    """
    n = means.shape[1]
    log_det = cholesky_log_det(precisions_chol)
    n_comp = means.shape[0]
    shift = np.einsum("cj,cjk->ck", means, precisions_chol)
    if X.ndim == 2:
        # one product against the stacked factors: (N, n) @ (n, C * n)
        stacked = np.swapaxes(precisions_chol, 0, 1).reshape(n, n_comp * n)
        Y = small_matmul(X, stacked).reshape(X.shape[0], n_comp, n) - shift
        maha = row_sq_norms(Y, axis=2)
    else:
        # component-specific points: Y[c] = X[c] @ U_c, summed column by column
        Y = X[:, :, 0, None] * precisions_chol[:, None, 0, :]
        for j in range(1, n):
            Y += X[:, :, j, None] * precisions_chol[:, None, j, :]
        Y -= shift[:, None, :]
        maha = row_sq_norms(Y, axis=2).T
    return -0.5 * (n * np.log(2 * np.pi) + maha) + log_det


def row_sq_norms(Y, axis):
    """Sum of squares along a short axis, without einsum's overhead."""
    Y = np.moveaxis(Y, axis, 0)
    out = Y[0] * Y[0]
    for k in range(1, Y.shape[0]):
        out += Y[k] * Y[k]
    return out


def logsumexp_rows(a):
    """``log(sum(exp(a), axis=1))``, stable for rows with -inf entries (-inf for a row
    of them: a density that underflows everywhere, far from every component)."""
    top = a.max(axis=1)
    top = np.where(np.isfinite(top), top, 0.0)
    with np.errstate(divide="ignore"):
        return np.log(np.exp(a - top[:, None]).sum(axis=1)) + top


def normalized_rows(log_p):
    """``(logsumexp_rows(log_p), exp(log_p) / sum(exp(log_p), axis=1))`` in one pass.

    The log-normalizer and the posteriors (activations, responsibilities) of
    rows of finite log-weights: each row shifted by its maximum, exponentiated
    once and divided by its sum. Equal to :func:`logsumexp_rows` and to
    ``exp(log_p - logsumexp_rows(log_p))`` up to rounding; a row without a
    finite entry gives NaN posteriors (callers that must answer there, as
    :func:`~lpv_estimators.policy.mixture.activation_logs` far from every
    component, make the row finite first).
    """
    top = log_p.max(axis=1, keepdims=True)
    post = np.exp(log_p - top)
    total = post.sum(axis=1, keepdims=True)
    post /= total
    return (np.log(total) + top)[:, 0], post


def small_matmul(X, M):
    """``X @ M`` for a narrow ``X``: a sum of outer products, which beats
    GEMM when ``X`` has only a few columns (state dimensions)."""
    if X.shape[1] > 6:
        return X @ M
    out = X[:, 0, None] * M[0]
    for k in range(1, X.shape[1]):
        out += X[:, k, None] * M[k]
    return out


def row_chunks(n_rows, width, size=2 ** 17):
    """Slices of consecutive rows, about ``size / width`` rows each (at least 256).

    Per-sample temporaries of ``width`` columns then stay about 1 MB however
    many samples there are: they stay in cache, so the time grows linearly
    with the number of samples, which whole-array temporaries of many
    megabytes do not.
    """
    step = max(256, size // max(int(width), 1))
    return [slice(start, min(start + step, n_rows)) for start in range(0, n_rows, step)]
