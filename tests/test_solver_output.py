"""The QP backends print nothing into the user's output."""

import numpy as np
import scipy.sparse as sp

from lpv_estimators._core.qp_backend import _solve_qp


def test_osqp_prints_nothing(capfd):
    """osqp 1.x writes "Polishing not needed ..." on file descriptor 1 when no
    constraint is active, whatever its verbose setting."""
    print("before")
    x, used = _solve_qp(sp.identity(2, format="csc"), np.array([1.0, 1.0]),
                        np.array([[1.0, 0.0]]), np.array([10.0]), "osqp")
    print("after")
    out, err = capfd.readouterr()
    assert used == "osqp"
    np.testing.assert_allclose(x, [-1.0, -1.0], atol=1e-6)
    assert out == "before\nafter\n"
    assert err == ""
