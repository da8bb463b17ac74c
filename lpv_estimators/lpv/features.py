"""Quadratic features of the samples: the sums LPV-EM takes over them, as matrix products.

With ``z_i = (1, alpha_i, xi_i, xi_dot_i)`` (``alpha`` left out when it is
the state, the quasi-LPV case), every per-sample quantity of an EM
iteration is a quadratic form in ``z_i``, and every sum it takes is a
weighted sum of ``z_i z_i^T``:

* the E-step's Mahalanobis distances (of ``alpha`` to the component's
  Gaussian, of the velocity to the component's dynamics) are
  ``z_i^T Q_c z_i`` (:meth:`QuadraticFeatures.coefficients`);
* the M-step's moments (the Gaussians of ``alpha``, the forward and inverse
  least squares, the noise covariances) are blocks of
  ``sum_i r_ic z_i z_i^T`` (:meth:`QuadraticFeatures.moments`).

Both are one matrix product with the rows ``vech(z_i z_i^T)``, which are
computed once per fit when they fit in memory, else a cache-sized block of
rows at a time. An EM iteration then costs two narrow matrix products over
the samples instead of a dozen passes over ``(n_samples, C, n)`` arrays.
"""

import numpy as np

from ..policy.gaussian import row_chunks

__all__ = ["QuadraticFeatures"]

_MAX_STORED = 2 ** 22  # feature entries kept in memory (32 MB); above, recomputed per block


class QuadraticFeatures:
    """The rows ``vech(z_i z_i^T)`` of ``z_i = (1, alpha_i, xi_i, xi_dot_i)``.

    Parameters
    ----------
    alpha, state, velocity : ndarray of shape (n_samples, m), (n_samples, n), (n_samples, n)
        ``alpha`` may be ``state`` itself (quasi-LPV): then it is not repeated.

    Attributes
    ----------
    alpha, state, velocity : slice
        Their columns in ``z``; column 0 is the constant 1.
    """

    def __init__(self, alpha, state, velocity):
        quasi = alpha is state
        n_samples, n = state.shape
        parts = [np.ones((1, n_samples))] + ([] if quasi else [alpha.T]) + [state.T, velocity.T]
        self._z = np.vstack(parts)  # (k, n_samples): products of contiguous rows, 3x faster
        m = 0 if quasi else alpha.shape[1]
        self.state = slice(1 + m, 1 + m + n)
        self.alpha = self.state if quasi else slice(1, 1 + m)
        self.velocity = slice(1 + m + n, 1 + m + 2 * n)
        self.size = self._z.shape[0]
        self._i, self._j = np.triu_indices(self.size)
        self._stored = (self._features(slice(None))
                        if n_samples * len(self._i) <= _MAX_STORED else None)

    def __len__(self):
        return self._z.shape[1]

    def _features(self, rows):
        # row a of the upper triangle at a time, samples along the rows: slices of
        # contiguous memory, no fancy indexing; returned as (n_rows, n_features)
        z = self._z[:, rows]
        out = np.empty((len(self._i), z.shape[1]))
        start = 0
        for a in range(self.size):
            stop = start + self.size - a
            np.multiply(z[a], z[a:], out=out[start:stop])
            start = stop
        return out.T

    def chunks(self, width):
        """Row blocks for per-sample work of ``width`` columns (one if the features are stored)."""
        if self._stored is not None:
            return [slice(0, len(self))]
        return row_chunks(len(self), max(width, len(self._i)))

    def block(self, rows):
        """The feature rows of a block from :meth:`chunks`."""
        return self._stored if self._stored is not None else self._features(rows)

    def moments(self, weights):
        """``sum_i w_ic z_i z_i^T`` for every column of ``weights``: shape (C, k, k)."""
        flat = np.zeros((weights.shape[1], len(self._i)))
        for rows in self.chunks(weights.shape[1]):
            flat += weights[rows].T @ self.block(rows)
        out = np.empty((weights.shape[1], self.size, self.size))
        out[:, self._i, self._j] = flat
        out[:, self._j, self._i] = flat
        return out

    def coefficients(self, Q):
        """Columns ``c`` with ``block(rows) @ c = z_i^T Q z_i``, for a stack ``Q`` (C, k, k)."""
        Q = 0.5 * (Q + np.swapaxes(Q, 1, 2))
        return (Q[:, self._i, self._j] * np.where(self._i == self._j, 1.0, 2.0)).T
