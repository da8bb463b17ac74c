"""Pose policies: position and orientation (``PoseLPVRegressor``, ``pose_velocities``)."""
