"""LPV-EM (paper section 2): :class:`~lpv_estimators.StableLPVRegressor`
(``estimator``) over pure E- and M-step functions (``em``, ``features``,
``hinge_barrier``: the Lyapunov-matrix step) and the warp's fit (``warp_fit``)."""
