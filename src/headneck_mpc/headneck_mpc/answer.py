"""Which state the MPC answers, and with which perturbation (ROS-free, integer-ns stamps).

The MPC node hands every validated input to :class:`AnswerPlanner` (joint state [q, qd] and
trunk state x[12:24] of a stamp t_k, perturbation d of a stamp) and asks :meth:`take` what to
answer. A state is complete once its joint and trunk parts with the same stamp are held; it
is answered with a perturbation:

- lockstep: every complete state, in stamp order, with exactly the perturbation of its stamp
  (a state waits for it; the older ones are answered first). A state repeated with the stamp
  of the last answer (the lockstep plant re-sends a tick after a lost message) gets the same
  torques again, without a solve.
- real time: only the newest complete state held, with the newest perturbation not newer than
  it and not older than ``perturbation_max_age_ns`` (none: it waits, counted once
  ``stale_perturbation`` if one exists but is too old; an answer with a perturbation older
  than its state, because d_k had not arrived yet, counts ``perturbation_behind``: the
  offline loop would have used d_k). Older complete states are dropped
  unanswered; ``states_dropped`` counts every tick between two answers that got no answer
  (held and superseded, or never received: the node's state queue is 1 deep). The plant
  covers such ticks with the MPC's policy.
- stall injection (testing, real time only): once ``stall_after`` answers have been given, the
  complete states of the next ``stall_ticks`` ticks (by stamp, from the first one held) are
  dropped unanswered (``stalled``); with ``stall_every`` > 0 the stall comes back every
  ``stall_every`` ticks after that first one (by stamp).

Inputs older than the last answered state are refused ('old'), stamps off the dt grid too
('off_grid'), perturbations not newer than the last ('not_newer').
"""

from collections import OrderedDict
from dataclasses import dataclass
from typing import Dict, Optional, Tuple

import numpy as np

from headneck_common.conventions import N_JOINT_STATE, N_STATE

PENDING_KEPT = 50
"""States/perturbations kept while waiting for their partners (ours: 0.25 s of ticks)."""
COUNTS = ('answered', 'repeated', 'states_dropped', 'stalled', 'stale_perturbation',
          'perturbation_behind')
"""Counter names of :attr:`AnswerPlanner.counts` (the node adds its own)."""


@dataclass(frozen=True)
class AnswerSettings:
    """Settings of :class:`AnswerPlanner`.

    Attributes:
        dt_ns: tick length, ns (> 0).
        lockstep: True: every state, exact-stamp perturbation; False: newest state only.
        perturbation_max_age_ns: real time: oldest perturbation (relative to the state) used.
        stall_after: real time, testing: answers before the injected stall; -1 = no stall.
        stall_ticks: ticks the injected stall lasts (0 = none).
        stall_every: ticks from one stall's start to the next (0 = one stall only;
            otherwise > stall_ticks).
    """

    dt_ns: int
    lockstep: bool
    perturbation_max_age_ns: int = 50_000_000
    stall_after: int = -1
    stall_ticks: int = 0
    stall_every: int = 0

    def __post_init__(self) -> None:
        if self.dt_ns <= 0:
            raise ValueError(f'dt_ns: must be > 0, got {self.dt_ns}')
        if self.perturbation_max_age_ns < 0:
            raise ValueError(f'perturbation_max_age_ns: must be >= 0, got '
                             f'{self.perturbation_max_age_ns}')
        if self.stall_ticks < 0:
            raise ValueError(f'stall_ticks: must be >= 0, got {self.stall_ticks}')
        if self.stall_every and self.stall_every <= self.stall_ticks:
            raise ValueError(f'stall_every: must be 0 or > stall_ticks ({self.stall_ticks}), '
                             f'got {self.stall_every}')
        if self.lockstep and self.stall_after >= 0 and self.stall_ticks > 0:
            raise ValueError('stall_at_tick: a stall is a real-time test (lockstep would '
                             'wait for the missing commands)')


@dataclass(frozen=True)
class Answer:
    """What to answer now.

    Attributes:
        stamp: t_k of the state answered, ns (the command's stamp).
        x: plant state (24) to solve for (None for a repeat).
        d: perturbation (6) to solve with (None for a repeat).
        tau: the previous torques (6, N m) for a repeat, else None.
    """

    stamp: int
    x: Optional[np.ndarray] = None
    d: Optional[np.ndarray] = None
    tau: Optional[np.ndarray] = None


class AnswerPlanner:
    """The tick decision of the MPC node (see the module docstring)."""

    def __init__(self, settings: AnswerSettings) -> None:
        self.settings = settings
        self._joint: 'OrderedDict[int, np.ndarray]' = OrderedDict()   # stamp -> [q, qd]
        self._trunk: 'OrderedDict[int, np.ndarray]' = OrderedDict()   # stamp -> x[12:24]
        self._accel: 'OrderedDict[int, np.ndarray]' = OrderedDict()   # stamp -> d
        self.last: Optional[tuple] = None
        """(stamp, torques) of the last answer, None before the first."""
        self._last_seen: Optional[int] = None   # newest stamp answered or stalled
        self._stale_counted: Optional[int] = None
        self._taken: Optional[Tuple[int, int]] = None
        """Real time: (state stamp, perturbation stamp) of the last answer :meth:`take` gave."""
        self._stall_start: Optional[int] = None
        self.counts: Dict[str, int] = {k: 0 for k in COUNTS}

    # -- inputs -----------------------------------------------------------------------------

    def _stamp_reason(self, stamp: int) -> Optional[str]:
        if stamp % self.settings.dt_ns != 0:
            return 'off_grid'
        if self.last is not None and stamp < self.last[0]:
            return 'old'
        return None

    @staticmethod
    def _store(buf: 'OrderedDict[int, np.ndarray]', stamp: int, value: np.ndarray) -> None:
        buf[stamp] = value
        buf.move_to_end(stamp)
        while len(buf) > PENDING_KEPT:
            buf.popitem(last=False)

    def offer_joint(self, stamp: int, xj: np.ndarray) -> Optional[str]:
        """Hold the joint state [q rad, qd rad/s] (12) of stamp ``stamp`` ns; None or the
        reason it is refused ('off_grid', 'old')."""
        reason = self._stamp_reason(stamp)
        if reason is None:
            self._store(self._joint, stamp, np.asarray(xj, dtype=float)[:N_JOINT_STATE])
        return reason

    def offer_trunk(self, stamp: int, trunk: np.ndarray) -> Optional[str]:
        """Hold the trunk state x[12:24] of stamp ``stamp`` ns; None or the reason."""
        reason = self._stamp_reason(stamp)
        if reason is None:
            self._store(self._trunk, stamp, np.asarray(trunk, dtype=float))
        return reason

    def offer_perturbation(self, stamp: int, d: np.ndarray) -> Optional[str]:
        """Hold the perturbation d (6) of stamp ``stamp`` ns; None or 'not_newer'."""
        if self._accel and stamp <= next(reversed(self._accel)):
            return 'not_newer'
        self._store(self._accel, stamp, np.asarray(d, dtype=float))
        return None

    # -- the decision -----------------------------------------------------------------------

    def _perturbation_for(self, stamp: int) -> Optional[np.ndarray]:
        if self.settings.lockstep:
            return self._accel.get(stamp)
        best = None
        for s in reversed(self._accel):
            if s <= stamp:
                best = s
                break
        if best is None:
            return None
        if stamp - best > self.settings.perturbation_max_age_ns:
            if self._stale_counted != stamp:
                self._stale_counted = stamp
                self.counts['stale_perturbation'] += 1
            return None
        self._taken = (stamp, best)
        return self._accel[best]

    def _state(self, stamp: int) -> np.ndarray:
        x = np.empty(N_STATE)
        x[:N_JOINT_STATE] = self._joint[stamp]
        x[N_JOINT_STATE:] = self._trunk[stamp]
        return x

    def _drop_through(self, stamp: int) -> None:
        """Forget the states up to ``stamp`` and the perturbations older than the newest one
        not newer than ``stamp`` (real time may use it again)."""
        for buf in (self._joint, self._trunk):
            for s in [s for s in buf if s <= stamp]:
                del buf[s]
        older = [s for s in self._accel if s <= stamp]
        for s in older[:-1]:
            del self._accel[s]

    def _stalled(self, stamp: int) -> bool:
        st = self.settings
        if st.stall_after < 0 or st.stall_ticks == 0 or self.counts['answered'] < st.stall_after:
            return False
        if self._stall_start is None:
            self._stall_start = stamp
        offset = stamp - self._stall_start
        if st.stall_every:
            offset %= st.stall_every * st.dt_ns
        return offset < st.stall_ticks * st.dt_ns

    def _count_gap(self, stamp: int) -> None:
        if self._last_seen is not None and stamp > self._last_seen:
            self.counts['states_dropped'] += (stamp - self._last_seen) // self.settings.dt_ns - 1
        self._last_seen = stamp if self._last_seen is None else max(self._last_seen, stamp)

    def take(self) -> Optional[Answer]:
        """The next answer to give (call again until None: lockstep may have several), or None
        (nothing to answer yet). A solve answer must be followed by :meth:`answered`."""
        complete = [s for s in self._joint if s in self._trunk]
        if not complete:
            return None
        if self.last is not None and complete[-1] == self.last[0]:
            stamp, tau = self.last
            del self._joint[stamp], self._trunk[stamp]
            self.counts['repeated'] += 1
            return Answer(stamp, tau=tau)
        if self.settings.lockstep:
            stamp = complete[0]
            d = self._perturbation_for(stamp)
            return None if d is None else Answer(stamp, self._state(stamp), d)
        newest = complete[-1]
        if self._stalled(newest):
            self.counts['stalled'] += 1
            self._count_gap(newest)
            self._drop_through(newest)
            return None
        d = self._perturbation_for(newest)
        if d is None:
            return None   # wait for a perturbation (the older states are dropped then)
        return Answer(newest, self._state(newest), d)

    def ticks_since_answer(self, stamp: int) -> int:
        """Ticks from the last answered state to ``stamp`` (ns), 1 before the first answer:
        what :meth:`headneck_mpc.timed.TimedController.make_step` takes as ``ticks``."""
        if self.last is None:
            return 1
        return max(1, (int(stamp) - self.last[0]) // self.settings.dt_ns)

    def answered(self, stamp: int, tau: np.ndarray) -> None:
        """The state ``stamp`` has been answered with ``tau`` (a solve of :meth:`take`)."""
        if not self.settings.lockstep:
            self._count_gap(stamp)
            if self._taken is not None and self._taken[0] == stamp and self._taken[1] < stamp:
                self.counts['perturbation_behind'] += 1
            self._taken = None
        self.last = (stamp, np.array(tau, dtype=float))
        self.counts['answered'] += 1
        self._drop_through(stamp)


def policy_stamp(stamp: int, age: int, dt_ns: int, last_published: int) -> Optional[int]:
    """The stamp (ns) of the state a plan was solved for: that of the state just answered
    (``stamp``) minus the plan's ``age`` in ticks (a fallback answer keeps an older plan);
    None if a policy with that stamp or a newer one was published already."""
    solved = stamp - age * dt_ns
    return solved if solved > last_published else None


REFUSALS: Dict[str, str] = {
    'off_grid': 'is not a multiple of dt',
    'old': 'older than the last answered state',
    'not_newer': 'not newer than the last',
}
"""Warning text of each reason an ``AnswerPlanner.offer_*`` refuses an input."""


def refusal_text(reason: Optional[str], stamp: int) -> Optional[str]:
    """The warning for an input refused with ``reason`` (stamp in ns), or None if the input
    was taken (then the node runs the tick)."""
    text = REFUSALS.get(reason) if reason is not None else None
    return f'stamp {stamp} ns {text}' if text is not None else None
