"""What every estimator's fit stands on: the QP solver of the constrained M-steps
(``stable_qp`` with its closed-form and interior-point helpers ``lmi_2x2``,
``lmi_barrier``), the EM driver (``em``), dimensionless units (``units``), input
checks (``validation``), thread safety (``threads``) and the estimator mixins that
publish a fitted :mod:`lpv_estimators.policy` (``base``).

Private: nothing here is public API. Imports ``policy``, never a model package.
"""
