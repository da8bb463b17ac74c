"""Sampling chained segments the way a sensor records them.

A demonstration is a list of segments (positions and velocities on each
LASA demo's own clock, already mapped into the task's frame), each followed
by a pause at rest. Recording it means: sampling the positions on a clock
that knows nothing about where the segments end (a sampling phase, or a
fixed rate), adding position noise, deriving velocities from the noisy
positions (Savitzky-Golay or central differences) or sampling the true
ones, and adding velocity noise.
"""

from dataclasses import dataclass

import numpy as np
import scipy.signal

__all__ = ["Recording", "record_demonstration"]

VELOCITY_SOURCES = ("lasa", "savgol", "gradient")
SAVGOL_WINDOW = 7  # samples; polynomial order 2


@dataclass
class Recording:
    """How the demonstrations are recorded (see ``make_lasa_sequence``)."""

    subsample: int = 10
    keep_end: bool = True
    phase: object = 0.0          # fraction of a sampling period, or "random"
    rate: object = None          # Hz, or None: every ``subsample``-th sample
    position_noise: float = 0.0  # mm, standard deviation per coordinate
    velocity_noise: float = 0.0  # fraction of the demonstration's median speed
    velocities: str = "lasa"

    def is_default(self):
        return (self.keep_end and self.phase == 0.0 and self.rate is None
                and self.position_noise == 0.0 and self.velocity_noise == 0.0
                and self.velocities == "lasa")


def _phase(recording, rng):
    return rng.uniform() if recording.phase == "random" else float(recording.phase)


def _subsampled(time, pause, recording, rng, t_start):
    """Every ``subsample``-th sample of one segment from an offset of ``phase``
    periods, then ``pause`` seconds at rest (rounded to whole periods).

    Returns the segment's sample times on its own clock, the rest samples'
    times, its end and the next segment's start on the demonstration's clock.
    """
    sub = recording.subsample
    offset = int(round(_phase(recording, rng) * sub)) % sub
    local = time[offset::sub]
    if recording.keep_end and local[-1] < time[-1]:
        local = np.append(local, time[-1])
    period = (time[-1] - time[0]) / (len(time) - 1) * sub
    t_end = t_start + time[-1] - time[0]
    rest = t_end + period * np.arange(1, int(round(pause / period)) + 1)
    return local, rest, t_end, (rest[-1] + period if len(rest) else t_end)


def _clocked(time, pause, recording, t_start, ticks, last):
    """The ticks of a fixed-rate clock inside one segment and its pause
    (returned as in :func:`_subsampled`)."""
    t_end = t_start + time[-1] - time[0]
    inside = ticks[(ticks >= t_start) & ((ticks <= t_end) if last else (ticks < t_end))]
    local = inside - t_start + time[0]
    if recording.keep_end and (len(local) == 0 or local[-1] < time[-1]):
        local = np.append(local, time[-1])
    rest = ticks[(ticks >= t_end) & (ticks < t_end + pause)] if not last else ticks[:0]
    if recording.keep_end:
        rest = rest[rest > t_end]
    return local, rest, t_end, t_end + pause


def _derive(positions, times, recording):
    """Velocities of one continuously recorded piece."""
    if len(positions) < 2:
        return np.zeros_like(positions)
    if recording.velocities == "gradient" or len(positions) < SAVGOL_WINDOW:
        return np.gradient(positions, times, axis=0)
    period = float(np.median(np.diff(times)))
    return scipy.signal.savgol_filter(positions, SAVGOL_WINDOW, 2, deriv=1, delta=period,
                                      axis=0)


def record_demonstration(segments, pauses, recording, split_pieces, rng):
    """Sample one demonstration.

    Parameters
    ----------
    segments : list of (z, w, time)
        Complex positions and velocities of each segment on its own clock.
    pauses : sequence of float
        Seconds at rest after each segment (the last one is ignored).
    recording : Recording
    split_pieces : bool
        Whether each segment (with its pause) is a separate recording whose
        velocities are derived on their own (segments recorded apart and
        concatenated); otherwise the whole demonstration is one piece (with
        ``rate=None`` one piece per segment anyway: the sampling period
        changes from shape to shape).
    rng : RandomState

    Returns
    -------
    positions, velocities : ndarrays of shape (n, 2)
    times : ndarray of shape (n,)
    segment : ndarray of shape (n,) of int
        Index of the segment each sample belongs to. A segment ends when it
        arrives (its last sample, or the exact instant of rest with
        ``keep_end``); the samples at rest after that belong to the next
        segment, which has not started moving yet (see ``make_lasa_sequence``,
        ``pause``).
    """
    split_pieces = split_pieces or recording.rate is None
    if recording.rate is not None:
        total = sum(t[-1] - t[0] for _, _, t in segments) + sum(pauses[:-1])
        period = 1.0 / recording.rate
        ticks = _phase(recording, rng) * period + period * np.arange(
            int(np.floor(total / period)) + 1)
    t_start = 0.0
    Z, W, T, seg, owner = [], [], [], [], []
    for i, ((z, w, time), pause) in enumerate(zip(segments, pauses)):
        last = i == len(segments) - 1
        pause = 0.0 if last else pause
        if recording.rate is None:
            local, rest, t_end, t_next = _subsampled(time, pause, recording, rng, t_start)
        else:
            local, rest, t_end, t_next = _clocked(time, pause, recording, t_start, ticks,
                                                  last)
        zi = np.interp(local, time, z.real) + 1j * np.interp(local, time, z.imag)
        wi = np.interp(local, time, w.real) + 1j * np.interp(local, time, w.imag)
        Z.append(np.r_[zi, np.full(len(rest), z[-1])])
        W.append(np.r_[wi, np.zeros(len(rest), dtype=complex)])
        T.append(np.r_[local - time[0] + t_start, rest])
        seg.append(np.full(len(local) + len(rest), i))
        owner.append(np.r_[np.full(len(local), i), np.where(rest > t_end, i + 1, i)])
        t_start = t_next
    positions = np.concatenate(Z)
    positions = np.column_stack([positions.real, positions.imag])
    times, segment = np.concatenate(T), np.concatenate(seg)
    if recording.position_noise > 0:
        positions = positions + rng.normal(scale=recording.position_noise,
                                           size=positions.shape)
    if recording.velocities == "lasa":
        velocities = np.concatenate(W)
        velocities = np.column_stack([velocities.real, velocities.imag])
    else:
        velocities = np.empty_like(positions)
        pieces = segment if split_pieces else np.zeros_like(segment)
        for p in np.unique(pieces):
            rows = pieces == p
            velocities[rows] = _derive(positions[rows], times[rows], recording)
    if recording.velocity_noise > 0:
        scale = recording.velocity_noise * np.median(np.linalg.norm(velocities, axis=1))
        velocities = velocities + rng.normal(scale=scale, size=velocities.shape)
    return positions, velocities, times, np.concatenate(owner)
