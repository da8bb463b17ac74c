"""What every estimator's fit stands on: the least squares under stability LMIs of
the constrained M-steps (``stable_qp``, with its QP backends ``qp_backend``, its
cutting planes ``cutting_planes``, its results ``lsq_results``, the closed form
``lmi_2x2`` and the interior-point method ``lmi_barrier`` with its Newton steps
``barrier_newton`` and starts ``barrier_starts``), the EM driver (``em``),
dimensionless units (``units``), input checks (``validation``), thread safety
(``threads``) and the estimator mixins that publish a fitted
:mod:`lpv_estimators.policy` (``base``).

Private: nothing here is public API. Imports ``policy``, never a model package.
"""
