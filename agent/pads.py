"""Charger sharing: when the robot on a pad gives it up, who takes a free pad, and what a
robot with nothing left to do keeps for itself. Pure functions over charges and seconds.

Robots know each other only from what the ground relays: positions (``LOCAL_POSITION_NED``)
and charge (``BATTERY_STATUS.battery_remaining``, 1 %; a robot not heard counts as empty).
Every robot applies the same rules to the same figures, so their decisions agree without a
message of their own. The fleet is one kind of robot, so a robot reads a neighbour's
fraction with its own capacity and idle draw.

Why the rules are written in seconds of waiting: a robot that stands still still draws
``idle_w`` (electronics and camera, about 1.1 W on an e-puck), and a robot on a pad gains
the pad's power less that (2.5 W - 1.1 W). Two robots sharing one pad therefore gain only
about 0.3 W between them: a queue costs the waiter almost what the pad gives the holder,
and waiting, not driving, is what runs a queued robot flat (the demo's 0.1 Wh cell stands
idle for about 5 minutes from full).

The holder's rules (``holder_decision``; "the waiter" is the neediest robot stopped at the
pad's standoff; a robot's *budget* is how long it can wait idle before it is too low to dock):

1. *Leave for work.* A robot at work charges to its target (what the rest of its mission
   needs) while the waiter can wait that long: cut short, it would only come back sooner, and
   the pad gives the same power to whoever is on it. If the waiter's budget is shorter than
   the holder's time to its target, the holder leaves as soon as it can carry on with what
   comes next with the comfort spare (``go_on_frac``); if it is shorter even than the time to
   that, the holder gives most of the spare up and leaves as soon as it can do its next item
   and get back to a charger with the reserve (``go_on_bare_frac``). Leaving for work is not a
   swap: the holder does not stay in the queue.
2. *A finished robot keeps a reserve for itself.* A robot with no mission work left gives a
   pad up only while it holds ``keep_frac``: the reserve, plus the idle draw while the waiter
   charges up to what the holder holds now, plus the way back; it then waits its turn at the
   standoff (or parks, with plenty) and can outwait the robot it let on. It gives way when it
   holds that and the waiter needs the pad more (the lead; a robot about to run flat gets it by
   rule 3). While nobody waits it stays on the pad (charged, it neither drains nor drives).
   Robots still at work get the pad from it this way: a finished robot must outlast them, not
   keep a full charge (five idle e-pucks draw 5.5 W, more than two pads give). Off a pad it
   goes to charge while it still holds the reserve and ``queue_reserve_j`` (one whole charge
   of another robot ahead of it), so it never joins a queue it cannot outwait, and it queues
   where it is rather than drive across the map.
3. *Swap only for a robot about to run flat.* The holder gives the pad up and waits its turn
   at the standoff only when the waiter has less than ``HANDOVER_S`` + ``SWAP_NOTICE_S`` of
   budget left, could not wait until the holder can leave under 1 or 2 (with ``HANDOVER_S``
   for the one to drive off and the other to dock), and the holder holds ``SWAP_LEAD_FRAC``
   more than it.

Why two robots no longer ping-pong. The old rule swapped whenever a waiter fell below 8 % and
the holder held 10 % more, whatever the holder needed, and both then swapped back and forth
each time the other fell below 8 %: seed 4 saw five swaps in ten minutes at one pad, because
two robots at one pad gain only ~0.3 W between them and each swap costs a drive-off and a
docking. Now the holder's own need decides: it keeps the pad when it can be off to work
before the waiter runs flat, it leaves for work as soon as it can do its next item when
someone is about to run flat, and it swaps only at the last moment (``SWAP_NOTICE_S``), so
each robot holds the pad for as long as the other can wait: a swap back needs the giver, who
held ``SWAP_LEAD_FRAC`` more, to have fallen to the last moment itself. Swaps
happen only while *both* robots cannot do even their next item; on seed 4's pair that is one
swap each way instead of five (``tests/agent/test_pad_sharing.py`` plays it out). There is no
hard cap on swaps per pair: a cap would turn the swap it refuses into a robot run flat.
Hand-overs between finished robots (rule 2) need the lead each way, so each keeps the pad at
least 2 x ``RELEASE_LEAD_FRAC`` x capacity / (pad power) (about a minute on the demo's cell).

Who takes a free pad (``my_turn``): the neediest robot near it (lowest charge, ties to the
lower id), so two waiters never dock at once; one that has not taken it within
``TURN_TIMEOUT_S`` is passed over. A robot at work heading for a taken pad goes to another pad
within reach, a free one or else one whose holder holds ``RELEASE_LEAD_FRAC`` more than it (it
will make way soon: a finished robot sitting on it charged, or one about to go on;
``will_make_way``), unless the holder here holds that much more itself; a finished robot
queues where it is (``divert_worthwhile``).

What is left to chance: a robot at work that arrives at a pad below the charge it needs to
outwait the holder's next item, with no other pad within reach, can still run flat: the
battery check that turns robots back (``agent.battery``) budgets the way to the pad, not a
queue.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Sequence

RELEASE_LEAD_FRAC = 0.20  # a finished robot gives its pad to a waiting one holding this much less
SWAP_LEAD_FRAC = 0.10  # a holder swaps its pad for a robot about to run flat only holding this much more
FLAT_FRAC = 0.03  # a waiting robot's budget ends here, not at zero: it must still dock
HANDOVER_S = 6.0  # the holder drives off (or backs out to the standoff) and the waiter docks: 3-6 s in the demo
SWAP_NOTICE_S = 10.0  # a swap waits until the waiter has only this long (and a hand-over) left: every hold is as long as it can be
TURN_TIMEOUT_S = 8.0  # a free pad's neediest waiter that has not taken it by then is passed over


class PadAction(Enum):
    KEEP = "keep"  # stay on the pad
    LEAVE = "leave"  # give it up and go on (with the mission, or a finished robot: park or wait near)
    SWAP = "swap"  # give it up to a robot about to run flat and wait our turn at the standoff


@dataclass(frozen=True)
class PadEnergy:
    """One robot's view of the energy at a pad (the fleet is one kind of robot)."""

    capacity_j: float
    idle_w: float  # drawn standing still [W]
    pad_w: float  # the pad's charging power [W]
    reserve_frac: float  # the battery manager's reserve
    target_frac: float  # the fleet's charge target (the battery-sparing window)

    def wait_s(self, frac: float) -> float:
        """Seconds a robot holding ``frac`` can wait idle before it is too low to dock (``FLAT_FRAC``)."""
        return max(frac - FLAT_FRAC, 0.0) * self.capacity_j / self.idle_w

    def charge_s(self, from_frac: float, to_frac: float) -> float:
        """Seconds on the pad from ``from_frac`` to ``to_frac`` (0 when already there)."""
        gain_w = self.pad_w - self.idle_w
        if to_frac <= from_frac:
            return 0.0
        return math.inf if gain_w <= 0 else (to_frac - from_frac) * self.capacity_j / gain_w

    def queue_reserve_j(self) -> float:
        """Energy [J] to wait idle while one robot ahead charges from the reserve to the target."""
        return self.idle_w * self.charge_s(self.reserve_frac, self.target_frac)

    def keep_frac(self, waiter_frac: float, holder_frac: float, trip_j: float = 0.0) -> float:
        """What a finished robot holding ``holder_frac`` keeps before it lets ``waiter_frac`` on: the
        reserve, the idle draw while the waiter charges up to what the holder holds now (then a
        finished waiter gives the pad back by the lead, and one at work can mostly go on), and
        ``trip_j`` for the way back to the pad."""
        up_to = min(holder_frac, self.target_frac)
        wait_j = self.idle_w * self.charge_s(_known(waiter_frac), up_to)
        return self.reserve_frac + (wait_j + trip_j) / self.capacity_j


@dataclass(frozen=True)
class Waiter:
    robot_id: int
    frac: float  # relayed charge; NaN when not heard


@dataclass(frozen=True)
class Holder:
    """The robot on the pad, as it sees itself."""

    robot_id: int
    soc_frac: float
    target_frac: float  # where its charge stops
    finished: bool  # no mission work left (ready, or holding for the link)
    go_on_frac: float = 0.0  # at work: the charge to carry on with what comes next, with the spare
    go_on_bare_frac: float = 0.0  # ... with little spare: the next item and the way back, with the reserve
    trip_j: float = 0.0  # a finished robot: the way back to the pad from where it would wait


@dataclass(frozen=True)
class PadDecision:
    action: PadAction
    waiter: Waiter | None = None
    why: str = ""


def _known(frac: float) -> float:
    return frac if math.isfinite(frac) else 0.0


def neediest(waiters: Sequence[Waiter]) -> Waiter | None:
    """The lowest charge (not heard: empty), ties to the lower id."""
    return min(waiters, key=lambda w: (_known(w.frac), w.robot_id), default=None)


def holder_decision(holder: Holder, waiters: Sequence[Waiter], energy: PadEnergy) -> PadDecision:
    """Keep the pad, leave it, or swap it (the module docstring's rules 1-3)."""
    waiter = neediest(waiters)
    if waiter is None:
        return PadDecision(PadAction.KEEP)
    soc, w = holder.soc_frac, _known(waiter.frac)
    budget_s = energy.wait_s(w)

    def flat_before(frac: float) -> bool:  # the waiter runs flat before we reach ``frac`` and hand over
        return budget_s < energy.charge_s(soc, frac) + HANDOVER_S

    if holder.finished:  # it needs no target, only to outwait the robot it lets on: the lead decides
        keep = energy.keep_frac(w, soc, holder.trip_j)
        if soc >= keep and soc >= w + RELEASE_LEAD_FRAC:
            return PadDecision(PadAction.LEAVE, waiter, f"finished, holding {soc:.0%} >= {keep:.0%} to wait")
        leave_at = max(keep, w + RELEASE_LEAD_FRAC)
    else:
        if soc >= holder.go_on_frac and flat_before(holder.target_frac):
            return PadDecision(PadAction.LEAVE, waiter, "can go on; it could not wait for our target")
        if soc >= holder.go_on_bare_frac and flat_before(min(holder.go_on_frac, holder.target_frac)):
            return PadDecision(PadAction.LEAVE, waiter, "can do the next item; it would run flat waiting")
        leave_at = min(holder.go_on_bare_frac, holder.target_frac)
    if budget_s < HANDOVER_S + SWAP_NOTICE_S and flat_before(leave_at) and soc >= w + SWAP_LEAD_FRAC:
        return PadDecision(PadAction.SWAP, waiter, "it would run flat before we could leave")
    return PadDecision(PadAction.KEEP, waiter)


def my_turn(robot_id: int, frac: float, contenders: Sequence[Waiter]) -> bool:
    """Is this robot the one to take a free pad, among ``contenders`` (the others near it)?"""
    first = neediest([Waiter(robot_id, frac), *contenders])
    return first is not None and first.robot_id == robot_id


def will_make_way(frac: float, holder_frac: float) -> bool:
    """Will the robot on a pad soon give it to us? Likely when it holds ``RELEASE_LEAD_FRAC`` more than
    we do: a finished robot then does once it also holds what it keeps, and one at work that holds
    that much is near its target."""
    return math.isfinite(holder_frac) and holder_frac >= _known(frac) + RELEASE_LEAD_FRAC


def divert_worthwhile(frac: float, holder_frac: float, *, finished: bool, gave_it_up: bool) -> bool:
    """Go to another pad within reach (free, or ``will_make_way``) rather than queue at this taken one?

    A finished robot never: it holds the reserve to outwait the holder (rule 2), and a drive across
    the map can end at a pad taken meanwhile, with less. A robot at work that has just given this
    pad up: yes. Otherwise yes, unless the holder holds ``RELEASE_LEAD_FRAC`` more than we do: it
    will make way for us soon."""
    if finished:
        return False
    return gave_it_up or not will_make_way(frac, holder_frac)
