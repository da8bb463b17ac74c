"""Task sequences chained from real LASA shapes (a stand-in for the paper's
mouse-drawn and kinaesthetic demonstrations, which are not public)."""

import numbers

import numpy as np
from sklearn.utils import Bunch, check_random_state

from ._lasa import _read, lasa_shape_names
from ._recording import VELOCITY_SOURCES, Recording, record_demonstration

__all__ = ["make_lasa_sequence"]


def _similarity(p0, p1, q0, q1):
    """Complex affine map ``z -> a z + b`` sending p0 -> q0 and p1 -> q1
    (a rotation, a uniform scale and a translation of the plane)."""
    a = (q1 - q0) / (p1 - p0)
    return a, q0 - a * p0


def _default_attractors(n_subtasks, periodic, length):
    """Vertices of a regular polygon whose chords are ``length`` long.

    Periodic: S vertices visited cyclically. Left-to-right: S + 1 vertices,
    the first one being where the demonstrations start (not an attractor).
    """
    n_vertices = n_subtasks if periodic else n_subtasks + 1
    n_vertices = max(n_vertices, 3)
    radius = length / (2 * np.sin(np.pi / n_vertices))
    angles = np.pi / 2 - 2 * np.pi * np.arange(n_vertices) / n_vertices
    vertices = radius * np.exp(1j * angles)
    if periodic:
        return vertices[-1], vertices[:n_subtasks]
    return vertices[0], vertices[1:n_subtasks + 1]


def _check_range(value, name, high):
    """``value`` as a (low, high) range within [0, high]."""
    low_high = (value, value) if np.isscalar(value) else tuple(value)
    if len(low_high) != 2 or not all(np.isfinite(v) and 0 <= v <= high for v in low_high) \
            or low_high[0] > low_high[1]:
        raise ValueError(f"{name} must be a number or a (low, high) range in [0, {high}], "
                         f"got {value!r}.")
    return tuple(float(v) for v in low_high)


def _check_recording(subsample, keep_end, phase, rate, position_noise, velocity_noise,
                     velocities):
    if not (phase == "random" or (np.isscalar(phase) and not isinstance(phase, str)
                                  and 0 <= phase < 1)):
        raise ValueError(f"phase must be in [0, 1) or 'random', got {phase!r}.")
    if rate is not None and not (np.isfinite(rate) and rate > 0):
        raise ValueError(f"rate must be a positive number of Hz or None, got {rate!r}.")
    for value, name in ((position_noise, "position_noise"),
                        (velocity_noise, "velocity_noise")):
        if not (np.isfinite(value) and value >= 0):
            raise ValueError(f"{name} must be a non-negative number, got {value!r}.")
    if velocities not in VELOCITY_SOURCES:
        raise ValueError(f"velocities must be one of {VELOCITY_SOURCES}, got {velocities!r}.")
    return Recording(subsample, bool(keep_end), phase, rate, float(position_noise),
                     float(velocity_noise), velocities)


def make_lasa_sequence(shapes, *, periodic=False, n_cycles=2, subsample=10,
                       segment_length=60.0, keep_end=True, phase=0.0, rate=None,
                       position_noise=0.0, velocities="lasa", velocity_noise=0.0,
                       pause=0.0, gap=0.0, random_state=None):
    """Chain real LASA shapes into demonstrations of a task sequence.

    Subtask ``k`` is the LASA shape ``shapes[k]``. In every demonstration the
    k-th segment is a demonstration of that shape mapped by a similarity
    (rotation, uniform scale, translation) so that it ends exactly at the
    subtask's attractor ``attractors[k]`` and (for ``k >= 1``, or in later
    cycles) starts exactly where the previous segment ended, i.e. at the
    previous attractor. The first segment of each demonstration is mapped by
    one similarity per shape (the mean start of its demos to a common start
    region), so the demonstrations start at different places, as LASA's do.
    Velocities are mapped consistently (``v -> a v``).

    Parameters
    ----------
    shapes : sequence of str
        LASA shape names (see :func:`lasa_shape_names`), one per subtask.
    periodic : bool, default=False
        False: a left-to-right task; the demonstrations end at the last
        attractor. True: the subtasks repeat cyclically ``n_cycles`` times.
    n_cycles : int, default=2
        Number of cycles per demonstration (periodic only).
    subsample : int, default=10
        Keep every ``subsample``-th sample of each LASA demonstration.
    segment_length : float, default=60.0
        Distance in mm between consecutive attractors (the attractors sit
        on a regular polygon).
    keep_end : bool, default=True
        Keep the exact last sample of every segment (at rest at its
        attractor: LASA's last velocity is exactly 0). False: only the
        samples of the recording clock, as a sensor would give.
    phase : float in [0, 1) or "random", default=0.0
        Where the recording clock ticks, as a fraction of a sampling period:
        with ``rate=None`` the first sample kept of each segment's LASA demo
        is ``round(phase * subsample)``; with a ``rate``, the first tick of
        each demonstration. ``"random"``: uniform, drawn per segment
        (``rate=None``) or per demonstration.
    rate : float or None, default=None
        Record at this rate (Hz) on one clock per demonstration that runs on
        through the segments and pauses, by linear interpolation of the
        LASA positions and velocities (``subsample`` is then unused). None:
        every ``subsample``-th sample of each segment.
    position_noise : float, default=0.0
        Standard deviation (mm) of white noise added to every coordinate of
        every sampled position.
    velocities : {"lasa", "savgol", "gradient"}, default="lasa"
        ``"lasa"``: the LASA velocities, mapped and sampled. ``"savgol"``:
        derived from the (noisy) sampled positions by a Savitzky-Golay
        filter (7 samples, quadratic, :func:`scipy.signal.savgol_filter`);
        ``"gradient"``: by central differences (:func:`numpy.gradient`).
        Derived per recording: the whole demonstration with a ``rate`` and
        no ``gap``, otherwise each segment with its pause.
    velocity_noise : float, default=0.0
        Standard deviation of white noise added to every velocity
        coordinate, as a fraction of the demonstration's median speed.
    pause : float or (low, high), default=0.0
        Seconds at rest (velocity 0, plus noise) at every hand-over, uniform
        in ``[low, high]`` per hand-over; at most 10 s. The pause belongs to
        the next subtask: a subtask ends on arrival at its attractor (its
        termination is certain there, eq. 18, so no model of the paper's
        class can stay in it at rest), and the rest that follows is the
        next subtask's wait before it moves (see "Pauses: which subtask they
        belong to" in the task-sequences guide, ``docs/sequences.rst``).
    gap : float or (low, high), default=0.0
        Distance (mm) between a segment's end and the start of the next one,
        in a uniformly random direction, length uniform in ``[low, high]``
        per hand-over; at most ``segment_length / 2``. The segments are then
        mapped from that start to their attractor (recorded apart and
        concatenated); every segment still ends at its attractor.
    random_state : int, RandomState instance or None, default=None
        Which LASA demonstration of each shape goes into which chained
        demonstration (a random pairing per subtask and cycle), and the
        draws of ``phase="random"``, the noise, the pauses and the gaps.

    Returns
    -------
    Bunch
        ``data`` (n_samples, 2) positions, ``target`` (n_samples, 2)
        velocities, ``sequence_ids`` (n_samples,) demonstration index,
        ``subtasks`` (n_samples,) ground-truth subtask index, ``attractors``
        (n_subtasks, 2), ``time`` (n_samples,) seconds since the start of the
        demonstration, ``shapes``, ``periodic``.

    Examples
    --------
    >>> from lpv_estimators.datasets import make_lasa_sequence
    >>> seq = make_lasa_sequence(["Angle", "CShape", "Sshape"], random_state=0)
    >>> seq.data.shape, seq.attractors.shape, len(set(seq.sequence_ids))
    ((2121, 2), (3, 2), 7)

    As recorded: a 100 Hz clock, 0.5 mm position noise, velocities by
    Savitzky-Golay, pauses of up to 0.5 s and 5 mm gaps at the hand-overs:

    >>> rec = make_lasa_sequence(["Angle", "CShape", "Sshape"], rate=100.0,
    ...                          keep_end=False, phase="random", position_noise=0.5,
    ...                          velocities="savgol", pause=(0.0, 0.5), gap=5.0,
    ...                          random_state=0)
    >>> bool(abs(float(rec.time[1] - rec.time[0]) - 0.01) < 1e-9)
    True
    """
    _check_chain(shapes, subsample, n_cycles, segment_length)
    recording = _check_recording(subsample, keep_end, phase, rate, position_noise,
                                 velocity_noise, velocities)
    pause = _check_range(pause, "pause", 10.0)
    gap = _check_range(gap, "gap", segment_length / 2)
    rng = check_random_state(random_state)
    n_sub = len(shapes)
    start_point, targets = _default_attractors(n_sub, periodic, float(segment_length))
    raw = [_read(name) for name in shapes]
    n_demos = min(len(r[0]) for r in raw)
    n_rounds = n_cycles if periodic else 1
    pairing = [[rng.permutation(n_demos) for _ in range(n_sub)] for _ in range(n_rounds)]
    # one common map per shape for the first segment (varied starts)
    first_pos = raw[0][0]
    mean_start = np.mean([p[0, 0] + 1j * p[0, 1] for p in first_pos])
    a0 = _similarity(mean_start, 0j, start_point, targets[0])[0]
    as_before = recording.is_default() and pause == (0.0, 0.0) and gap == (0.0, 0.0)
    X, V, ids, labels, times = [], [], [], [], []
    for d in range(n_demos):
        t_offset = 0.0
        prev_end = None
        segments, subtasks = [], []
        for r in range(n_rounds):
            for k in range(n_sub):
                pos, vel, time, _ = raw[k]
                j = pairing[r][k][d]
                z = pos[j][:, 0] + 1j * pos[j][:, 1]
                w = vel[j][:, 0] + 1j * vel[j][:, 1]
                a, b = _segment_map(z, a0, prev_end, targets[k], None if as_before else gap,
                                    rng)
                prev_end = targets[k]
                if not as_before:
                    segments.append((a * z + b, a * w, time[j]))
                    subtasks.append(k)
                    continue
                x, v, ts = _subsampled_segment(a * z + b, a * w, time[j], subsample)
                X.append(x)
                V.append(v)
                labels.append(np.full(len(x), k))
                ids.append(np.full(len(x), d))
                times.append(ts - ts[0] + t_offset)
                t_offset = times[-1][-1]
        if not as_before:
            pauses = rng.uniform(*pause, size=len(segments))
            x, v, t, segment = record_demonstration(segments, pauses, recording,
                                                    gap != (0.0, 0.0), rng)
            X.append(x)
            V.append(v)
            times.append(t)
            labels.append(np.asarray(subtasks)[segment])
            ids.append(np.full(len(x), d))
    return Bunch(
        data=np.vstack(X), target=np.vstack(V), sequence_ids=np.concatenate(ids),
        subtasks=np.concatenate(labels), time=np.concatenate(times),
        attractors=np.column_stack([targets.real, targets.imag]),
        shapes=list(shapes), periodic=bool(periodic),
    )


def _check_chain(shapes, subsample, n_cycles, segment_length):
    """The shape names and sizes of :func:`make_lasa_sequence`, or a ``ValueError``."""
    if isinstance(shapes, str) or len(shapes) < 1:
        raise ValueError("shapes must be a non-empty sequence of LASA shape names.")
    names = lasa_shape_names("single")
    for name in shapes:
        if name not in names:
            raise ValueError(f"Unknown LASA shape {name!r}; valid names are {names}.")
    for value, label in ((subsample, "subsample"), (n_cycles, "n_cycles")):
        if isinstance(value, bool) or not isinstance(value, numbers.Integral) or value < 1:
            raise ValueError(f"{label} must be a positive int, got {value!r}.")
    if not (np.isfinite(segment_length) and segment_length > 0):
        raise ValueError(f"segment_length must be positive, got {segment_length!r}.")


def _segment_map(z, a0, prev_end, target, gap, rng):
    """The similarity ``z -> a z + b`` of a segment that ends at ``target``: the first
    segment's common rotation ``a0``, shifted; a later one's from where the previous
    ended (``prev_end``, moved by a random gap in ``gap``, None: none) to ``target``."""
    if prev_end is None:
        return a0, target - a0 * z[-1]
    start = prev_end
    if gap is not None:
        start = start + rng.uniform(*gap) * np.exp(2j * np.pi * rng.uniform())
    return _similarity(z[0], z[-1], start, target)


def _subsampled_segment(z, w, time, subsample):
    """Every ``subsample``-th sample of a mapped segment (complex positions ``z`` and
    velocities ``w``), its exact end point kept: ``(positions, velocities, times)``."""
    zs, ws, ts = z[::subsample], w[::subsample], time[::subsample]
    if (len(z) - 1) % subsample:
        zs, ws, ts = np.append(zs, z[-1]), np.append(ws, w[-1]), np.append(ts, time[-1])
    return np.column_stack([zs.real, zs.imag]), np.column_stack([ws.real, ws.imag]), ts
