"""What a stability-constrained least squares returns, and what a fit counts of them.

:func:`~lpv_estimators._core.stable_qp.solve_stable_lsq` answers with a
:class:`StableLSQResult`: the certified minimizer, the solver work it took,
and per block a :class:`BlockWarmStart` (the active cut directions and the
interior-point method's restart point) that the next call on a nearby problem
(the next EM iteration's M-step) starts from. :class:`SolverDiagnostics`
accumulates the results of a whole fit; the estimators publish it as
``solver_info_``.

Plain data, apart from the solving stages, so that the model packages (which
keep warm starts and diagnostics across EM iterations) and the cutting-plane
loop (:mod:`~lpv_estimators._core.cutting_planes`, which builds the results)
share one definition.
"""

from dataclasses import dataclass, field

import numpy as np

__all__ = ["BlockWarmStart", "SolverDiagnostics", "StableLSQResult"]


@dataclass
class StableLSQResult:
    """Solution of :func:`~lpv_estimators._core.stable_qp.solve_stable_lsq`.

    Attributes
    ----------
    x : ndarray of shape (n_variables,)
        Minimizer; every constrained block satisfies its LMI exactly.
    cuts : list of BlockWarmStart
        Per block: the active cut directions, reusable as a warm start.
    n_solves : int
        Number of QP solves (0 when the unconstrained optimum was feasible).
    solver : str or None
        Backend that produced the last solve.
    max_repair : float
        Largest eigenvalue shift applied by the final certificate.
    """

    x: np.ndarray
    cuts: list = field(default_factory=list)
    n_solves: int = 0
    solver: str | None = None
    max_repair: float = 0.0
    n_fallbacks: int = 0  # solves answered by another backend than the requested one
    by_solver: dict = field(default_factory=dict)  # backend -> number of solves
    n_newton: int = 0  # Newton steps of the barrier method (0: not needed)
    barrier_chosen: bool = False  # the barrier point beat the QP's (repaired) answer
    n_failed: int = 0  # QP solves that refined a certified answer and failed (ignored)


@dataclass
class BlockWarmStart:
    """Per-block warm start of :func:`~lpv_estimators._core.stable_qp.solve_stable_lsq`.

    ``interior``: the interior-point method's restart point of the block (its
    variables and its dual matrix in the unscaled problem's units), or None.
    """

    directions: list  # unit whitened cut directions that were active
    interior: tuple | None = None


@dataclass
class SolverDiagnostics:
    """What the QP solver did over a fit: reaches the estimator as ``solver_info_``."""

    requested: str
    n_calls: int = 0  # constrained least-squares problems
    n_solves: int = 0  # QP solves (cutting-plane rounds)
    n_fallbacks: int = 0
    max_repair: float = 0.0
    solvers_used: dict = field(default_factory=dict)
    n_newton: int = 0  # Newton steps of the barrier method
    n_barrier_chosen: int = 0  # problems answered by the barrier point
    n_failed: int = 0  # polishing QP solves that failed (the barrier point answered)
    n_kept: int = 0  # local systems kept from the last iteration: no backend solved them
    n_lyapunov_steps: int = 0  # accepted likelihood steps on P
    n_lyapunov_refused: int = 0  # trial steps on P that did not fit better

    def add(self, result):
        """Account for one :class:`StableLSQResult`."""
        self.n_calls += 1
        self.n_newton += result.n_newton
        self.n_barrier_chosen += int(result.barrier_chosen)
        self.n_failed += result.n_failed
        self.n_solves += result.n_solves
        self.n_fallbacks += result.n_fallbacks
        self.max_repair = max(self.max_repair, result.max_repair)
        for name, count in result.by_solver.items():
            self.solvers_used[name] = self.solvers_used.get(name, 0) + count

    def add_newton(self, n_newton):
        """Account for one problem solved by an interior-point method alone."""
        self.n_calls += 1
        self.n_newton += n_newton

    def merge(self, other):
        """Accumulate another fit stage's diagnostics (e.g. an HMM subtask's)."""
        self.n_calls += other.n_calls
        self.n_newton += other.n_newton
        self.n_barrier_chosen += other.n_barrier_chosen
        self.n_failed += other.n_failed
        self.n_kept += other.n_kept
        self.n_lyapunov_steps += other.n_lyapunov_steps
        self.n_lyapunov_refused += other.n_lyapunov_refused
        self.n_solves += other.n_solves
        self.n_fallbacks += other.n_fallbacks
        self.max_repair = max(self.max_repair, other.max_repair)
        for name, count in other.solvers_used.items():
            self.solvers_used[name] = self.solvers_used.get(name, 0) + count
        return self

    def as_dict(self):
        return dict(solver=self.requested, n_calls=self.n_calls, n_solves=self.n_solves,
                    n_fallbacks=self.n_fallbacks, solvers_used=dict(self.solvers_used),
                    max_repair=float(self.max_repair), n_newton=self.n_newton,
                    n_barrier_chosen=self.n_barrier_chosen, n_failed=self.n_failed,
                    n_kept=self.n_kept, n_lyapunov_steps=self.n_lyapunov_steps,
                    n_lyapunov_refused=self.n_lyapunov_refused)


def _as_block_warm_start(item):
    return item if isinstance(item, BlockWarmStart) else BlockWarmStart(list(item))
