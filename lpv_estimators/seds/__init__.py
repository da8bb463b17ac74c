"""The SEDS baseline (Khansari-Zadeh & Billard 2011):
:class:`~lpv_estimators.SEDSRegressor` (``estimator``) over its objective and
constraints as pure functions (``opt``)."""
