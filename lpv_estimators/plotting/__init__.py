"""Plots of fitted policies (matplotlib, the optional ``plot`` extra).

Every function draws on an existing :class:`~matplotlib.axes.Axes` when
``ax`` is given (or creates a figure when ``ax=None``) and returns a
:class:`~sklearn.utils.Bunch` of the matplotlib objects it made, so they can
be restyled or tested. matplotlib is imported only when a function is
called; install it with the ``plot`` extra (``pip install '.[plot]'`` from the
repository) or ``pip install matplotlib``.

The field plots (:func:`plot_streamlines`, :func:`plot_activations`,
:func:`plot_subtasks`) need a quasi-LPV model (``alpha = xi``, the case that
can be simulated). For a 2-D state they draw the whole field. For a state of
more dimensions they draw a **2-D slice through the attractor**: the plane
``{xi : xi_k = xi*_k for every k not in dims}`` spanned by the two state
coordinates ``dims`` (default ``(0, 1)``), passing through the attractor
``xi*`` (or the point ``through``). At every point of the plane they show the
``dims`` components of the model's velocity (its projection onto the plane)
and the activations there; demonstrations are drawn as their projections onto
the plane. :func:`plot_rollouts` and :func:`plot_demonstrations` draw 2-D
states on ordinary axes and 3-D states on 3-D axes.

Subtasks and components are numbered from 1 in the figures (``subtask 1 ..
S``, as in the paper), while the ``subtask=`` arguments and
``predict_subtasks`` use Python indices ``0 .. S-1``: index ``k`` is drawn as
subtask ``k + 1``.
"""

from .fields import plot_activations, plot_demonstrations, plot_lyapunov, plot_streamlines
from .poses import plot_angle_to_goal, plot_pose_paths
from .sequences import plot_rollouts, plot_subtasks

__all__ = [
    "plot_activations",
    "plot_angle_to_goal",
    "plot_demonstrations",
    "plot_lyapunov",
    "plot_pose_paths",
    "plot_rollouts",
    "plot_streamlines",
    "plot_subtasks",
]
