"""Fixed-rate scheduling of updates on samples with jittery stamps.

:class:`RateScheduler` decides, sample by sample, whether an update at most ``rate_hz`` is due. It keeps a
*due time* on a fixed grid of period ``P = 1 / rate_hz``: a sample at ``t`` triggers an update when
``t >= due - P/2`` (half a period of tolerance), and each update moves the due time on by one period.
After a gap (the due time more than half a period behind the sample) the due time restarts at the sample,
so a gap leaves no backlog that the next samples would drain at a higher rate. Over any stretch without
gaps the number of updates is the elapsed time times the rate, within one, whatever the jitter; the
updates keep a fixed phase on the grid (on a 500 Hz log at 100 Hz, every fifth sample, the first two
updates 6 ms apart and 10 ms from then on).

The rule it replaces, "at least ``0.9 P`` since the previous update", drops a sample whenever two
consecutive stamps are closer than 0.9 P, which jitter alone does: on a 100 Hz log with a few ms of stamp
jitter, ``--kin-update-hz 100`` skipped a tenth of the updates. With the due time, a 100 Hz log at 100 Hz
is never decimated (every sample is within half a period of its slot), and a 500 Hz log at 100 Hz updates
at every fifth sample.
"""
from __future__ import annotations

from ..errors import ConfigError


class RateScheduler:
    """Decides which samples trigger an update at most ``rate_hz`` (module docstring). ``rate_hz`` None:
    every sample does."""

    def __init__(self, rate_hz: float | None):
        if rate_hz is not None and not rate_hz > 0:
            raise ConfigError(f"update rate must be positive (or None: every sample), got {rate_hz}")
        self.period_ns = round(1e9 / rate_hz) if rate_hz else 0
        self.half_ns = self.period_ns // 2
        self.due_ns: int | None = None
        self.updates = 0
        self.skipped = 0

    def reset(self) -> None:
        self.due_ns = None
        self.updates = self.skipped = 0

    def would_trigger(self, t_ns: int) -> bool:
        """What :meth:`ready` would answer for ``t_ns``, without counting the sample or moving the due time."""
        t = int(t_ns)
        if not self.period_ns:
            return True
        due = t if self.due_ns is None or self.due_ns < t - self.half_ns else self.due_ns
        return t >= due - self.half_ns

    def ready(self, t_ns: int) -> bool:
        """Whether the sample at ``t_ns`` (non-decreasing from call to call) triggers an update; counts it."""
        t = int(t_ns)
        if not self.period_ns:
            self.updates += 1
            return True
        if self.due_ns is None or self.due_ns < t - self.half_ns:
            self.due_ns = t  # first sample, or after a gap: due now, and no backlog to catch up on
        if t >= self.due_ns - self.half_ns:
            self.due_ns += self.period_ns
            self.updates += 1
            return True
        self.skipped += 1
        return False
