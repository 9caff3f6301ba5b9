"""Fleet admission: when a new spacecraft is met, and where its samples wait meanwhile. No bus here.

Meeting a craft (its configuration into the core, its outputs declared on the bus, its first sample's
predictions) costs milliseconds; a fleet that appears at once (1,000 configurations in a second) met in
one go left the telemetry channel unread for seconds, and a channel not read holds its publishers back
until Zenoh closes their links. So craft are met a budget's slice of wall time per loop turn, and the
samples of a craft not yet met wait here, in order, never dropped: past `hold_samples` for one craft or
`hold_total` for all, the oldest craft waiting is met at once, whatever the budget.

A craft's way through: waiting (its configurations queued, its samples held) -> met (`meet` called) ->
greeted (its first sample taken, within a turn's budget, behind any held ones) -> served. A craft seen
without a configuration while one is asked for (`asked`) has its samples held too, up to
`hold_samples` (the newest), until the answer comes or the question is given up (`release`).

The node supplies the effects: `meet(craft, configs)` configures the craft and declares its outputs
(True if the craft is now served); `deliver(craft, payload)` hands one sample to the core; `started(craft)`
says whether the core has taken a sample of it; `forget(craft)` is told that a craft will not be met
(unusable configurations, or pushed out of a full queue: its samples are delivered all the same, and the
core reports an unknown spacecraft). `clock` is the wall clock (s) the budget is measured on.
"""

from __future__ import annotations

import math
import time
from collections import deque
from collections.abc import Callable

from nutmon.service.monitor import BoundedDict

__all__ = ["Admission"]


class Admission:
    """The craft waiting to be met and the samples held for them (see the module's docstring)."""

    def __init__(
        self,
        max_waiting: int,
        hold_samples: int,
        hold_total: int,
        budget: float,
        meet: Callable[[str, list[bytes]], bool],
        deliver: Callable[[str, bytes], None],
        started: Callable[[str], bool],
        forget: Callable[[str], None],
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.hold_samples = hold_samples
        self.hold_total = hold_total
        self.budget = budget  # wall s of meeting per turn (at least one craft a turn)
        self._meet, self._deliver, self._started = meet, deliver, started
        self._forget, self._clock = forget, clock
        # craft -> its configurations, in order: waiting to be met (bounded like the core's crafts)
        self.waiting: BoundedDict = BoundedDict(max_waiting, on_evict=self._pushed_out)
        self.held: dict[str, deque[bytes]] = {}  # samples held per craft, in order
        self.held_count = 0
        # met, first sample not taken yet; those of them with held samples, oldest first
        self._greeting: dict[str, None] = {}
        self._greeted: dict[str, None] = {}
        self.deadline = math.inf  # wall s: the turn's budget ends (outside a turn, a test: no limit)
        self.met_this_turn = 0  # craft met since the turn started
        self.most_met_in_a_turn = 0

    @property
    def busy(self) -> bool:
        """Craft still to meet or greet: the loop should not pause."""
        return bool(self.waiting or self._greeted)

    def start_turn(self) -> None:
        self.deadline = self._clock() + self.budget
        self.met_this_turn = 0

    def offer_config(self, craft: str, payload: bytes) -> bool:
        """A configuration of a craft not served yet (or waiting): queued to be met; True if the craft
        was not waiting before (the caller may prepare for it, e.g. declare its telemetry key)."""
        configs = self.waiting.get(craft)
        new = configs is None
        if new:
            configs = self.waiting[craft] = []
        configs.append(payload)
        self.meet_some()
        return new

    def hold(self, craft: str, payload: bytes) -> bool:
        """A sample of a craft being met or greeted: held (True), or to be taken now (False)."""
        if craft in self.waiting:
            self._hold_for_meeting(craft, payload)
            return True
        if craft in self._greeting:  # met: its first sample, within a turn's budget, behind any held
            if craft in self.held or self._clock() >= self.deadline:
                self._hold_for_meeting(craft, payload)
                return True
            del self._greeting[craft]
        return False

    def hold_asked(self, craft: str, payload: bytes) -> None:
        """A sample of a craft whose configuration is being asked for: the newest `hold_samples` kept."""
        held = self.held.get(craft)
        if held is None:
            held = self.held[craft] = deque(maxlen=self.hold_samples)
        n = len(held)
        held.append(payload)
        self.held_count += len(held) - n  # a full one drops its oldest

    def release(self, craft: str) -> None:
        """Deliver the samples held for `craft`, in order."""
        held = self.held.pop(craft, ())
        self.held_count -= len(held)
        for payload in held:
            self._deliver(craft, payload)

    def drop(self, craft: str) -> None:
        """A craft the core no longer serves: not greeted any more; its held samples delivered (the core
        reports them as an unknown spacecraft's)."""
        if craft in self._greeting:
            del self._greeting[craft]
            self._greeted.pop(craft, None)
            self.release(craft)

    def meet_some(self, at_least_one: bool = False) -> None:
        """Meet waiting craft and greet met ones with held samples, oldest first, until the turn's budget
        is spent (one at least, if asked: progress whatever a turn costs)."""
        while self.waiting or self._greeted:
            if not at_least_one and self._clock() >= self.deadline:
                return
            at_least_one = False
            if self._greeted:  # held first samples first: they hold memory
                craft = next(iter(self._greeted))
                del self._greeted[craft]
                self._greeting.pop(craft, None)
                self.release(craft)
                continue
            craft, configs = self.waiting.popitem(last=False)
            self.met_this_turn += 1
            self.most_met_in_a_turn = max(self.most_met_in_a_turn, self.met_this_turn)
            if self._meet(craft, configs):
                self.release(craft)  # estimated, in order
                if not self._started(craft):  # no sample yet: its first waits for a turn's budget
                    self._greeting[craft] = None
            else:
                self._forget(craft)
                self.release(craft)  # the core reports an unknown spacecraft

    def _hold_for_meeting(self, craft: str, payload: bytes) -> None:
        """Keep a sample of a craft being met, in order; past the bounds, the oldest craft waiting is met
        now, whatever the budget."""
        held = self.held.get(craft)
        if held is None:
            held = self.held[craft] = deque()
        n = len(held)
        held.append(payload)
        self.held_count += len(held) - n  # one, unless an asked craft's bounded hold dropped its oldest
        if craft in self._greeting:
            self._greeted[craft] = None
        if len(held) >= self.hold_samples or self.held_count >= self.hold_total:
            deadline, self.deadline = self.deadline, -math.inf
            self.meet_some(at_least_one=True)
            self.deadline = deadline

    def _pushed_out(self, craft: str, _configs: list[bytes]) -> None:
        """A craft pushed out of a full queue (a flood of new ids): its samples go to the core."""
        self._forget(craft)
        self.release(craft)
