"""Whether the demonstrations head for the attractor LPV-EM learned.

LPV-EM learns the attractor from the inverse dynamics (eq. 12): every sample
says ``x* = x + A^{-1} x_dot``, whatever its speed. Samples that move slowly
far from the goal (a state held nearly still for part of the motion, such as
a tool carried before it is turned, or a slow start) therefore pull the
attractor towards them, and it can land near where the demonstrations
start. :func:`approach` measures how directly the demonstrated velocities
head for a point; :func:`unheaded_attractor` compares LPV-EM's attractor
with the demonstrations' mean end by it, and where the demonstrations head
for the attractor less than ``ATTRACTOR_APPROACH_FRACTION`` as directly, the
estimator fits again with the mean end as its attractor (and warns). The
mean end stands for the goal only where the demonstrations end together
(``ENDS_SPREAD_FRACTION``); where they stop far apart (recordings of a slow,
non-normal system cut long before it settles), nothing is checked.
"""

import numpy as np

__all__ = ["ATTRACTOR_APPROACH_FRACTION", "ENDS_SPREAD_FRACTION", "approach", "ends_together",
           "heads_for", "unheaded_attractor", "unheaded_message"]

#: LPV-EM's attractor is kept only where the demonstrations head for it (:func:`approach`)
#: at least this fraction as directly as for their mean end (:func:`heads_for`, which
#: reads it at every call)
ATTRACTOR_APPROACH_FRACTION = 0.5
#: the demonstrations end together where the RMS distance of their ends from the mean end
#: is at most this fraction of their starts' (:func:`ends_together`)
ENDS_SPREAD_FRACTION = 1.0 / 3.0


def approach(goal, states, velocities):
    """How directly the velocities head for ``goal``, from -1 (away) to 1 (straight at it).

    The mean, weighted by the speed, of the cosine between each sample's
    velocity and the direction from its state to ``goal``. Samples that do
    not move, or sit at ``goal``, weigh nothing; 0 when no sample moves. The
    same in any units (a shift or a common scale of states and ``goal``).

    Parameters
    ----------
    goal : ndarray of shape (n,)
    states, velocities : ndarrays of shape (n_samples, n)

    Returns
    -------
    float

    Examples
    --------
    >>> import numpy as np
    >>> from lpv_estimators.lpv.heading import approach
    >>> x = np.array([[1.0, 0.0], [0.0, 2.0]])
    >>> float(approach(np.zeros(2), x, -x))     # both straight at the origin
    1.0
    >>> float(approach(np.zeros(2), x, x))      # both straight away from it
    -1.0
    """
    heading = np.asarray(goal, dtype=float)[None] - states
    speed = np.linalg.norm(velocities, axis=1)
    distance = np.linalg.norm(heading, axis=1)
    moving = (speed > 0) & (distance > 0)
    if not moving.any():
        return 0.0
    cosines = np.sum(velocities[moving] * heading[moving], axis=1) / (
        speed[moving] * distance[moving])
    return float(np.sum(speed[moving] * cosines) / np.sum(speed[moving]))


def heads_for(to_learned, to_end):
    """Whether a learned attractor is kept, from the :func:`approach` towards it
    (``to_learned``) and towards the demonstrations' mean end (``to_end``).

    Kept where ``to_learned >= ATTRACTOR_APPROACH_FRACTION * to_end``, and
    wherever the demonstrations do not head for their own end (``to_end <= 0``:
    then the end is no better a goal).
    """
    return to_end <= 0 or to_learned >= ATTRACTOR_APPROACH_FRACTION * to_end


def ends_together(starts, ends):
    """Whether the demonstrations end together: the RMS distance of their ``ends`` from the
    mean end is at most ``ENDS_SPREAD_FRACTION`` of the RMS distance of their ``starts``
    from it (one demonstration always does). Arrays of shape (n_demos, n)."""
    end = ends.mean(axis=0)
    spread = np.sqrt(np.mean(np.sum((ends - end) ** 2, axis=1)))
    reach = np.sqrt(np.mean(np.sum((starts - end) ** 2, axis=1)))
    return bool(spread <= ENDS_SPREAD_FRACTION * reach)


def unheaded_attractor(fit, z, u, demo_ends):
    """The demonstrations' mean end where they do not head for ``fit``'s attractor, else None.

    Checked only where the demonstrations end together (:func:`ends_together`).

    Parameters
    ----------
    fit : (EMResult, TranslationWarp or None)
        The kept LPV-EM run and its warp (the attractor ``Phi^{-1}(z*)``).
    z, u : ndarrays of shape (n_samples, n)
        The states and velocities (any units: :func:`approach` is the same),
        the demonstrations one after another, each in time order.
    demo_ends : ndarray of int or None
        The demonstrations' last samples (None: one demonstration, the last
        sample).

    Returns
    -------
    None or (end, attractor, to_learned, to_end)
        The mean end and the learned attractor (shape (n,), in the units of
        ``z``) and the two :func:`approach` values.
    """
    best, warp = fit
    attractor = best.params.attractor
    if warp is not None and warp.n_steps:
        attractor = warp.inverse(attractor[None])[0]
    ends = np.asarray([len(z) - 1] if demo_ends is None or not len(demo_ends) else demo_ends,
                      dtype=int)
    starts = np.r_[0, ends[:-1] + 1]
    if not ends_together(z[starts], z[ends]):
        return None
    end = z[ends].mean(axis=0)
    to_learned, to_end = approach(attractor, z, u), approach(end, z, u)
    return None if heads_for(to_learned, to_end) else (end, attractor, to_learned, to_end)


def unheaded_message(distance, to_learned, to_end, what="attractor"):
    """The warning of a fit whose learned attractor is not kept: ``distance`` from the mean
    end (in the state's units), the two :func:`approach` values, and ``what`` the
    attractor is (a pose policy names its part)."""
    return (f"The {what} LPV-EM learned, {distance:.4g} from where the demonstrations end, "
            "is not kept: the demonstrated velocities head for it with a mean cosine of "
            f"{to_learned:+.2f}, against {to_end:+.2f} for their mean end (a state held "
            "nearly still for part of the motion, or recordings that stop early). The model "
            "is fitted again with the mean end as its attractor; pass attractor= to give it.")
