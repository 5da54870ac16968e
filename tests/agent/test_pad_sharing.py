"""Charger sharing (``agent.pads``): the holder's keep / leave / swap rules as pure functions,
a pair of robots at one pad played out second by second under the old and the new rule, and
one real run (twin and two agents) where a finished robot low on charge keeps its pad."""

from __future__ import annotations

import json
import math
import time

import pytest
from mcap.reader import make_reader

from agent import pads
from agent.pads import Holder, PadAction, PadEnergy, Waiter

from harness import Fleet, scenario_file

# the demo's cell (0.1 Wh), an e-puck standing still (electronics and camera), a 2.5 W pad
DEMO = PadEnergy(capacity_j=360.0, idle_w=1.1, pad_w=2.5, reserve_frac=0.10, target_frac=0.80)


def _working(soc: float, go_on: float, bare: float, target: float = 0.8, robot_id: int = 1) -> Holder:
    return Holder(robot_id, soc, target, finished=False, go_on_frac=go_on, go_on_bare_frac=bare)


def _finished(soc: float, robot_id: int = 1) -> Holder:
    return Holder(robot_id, soc, 0.8, finished=True, trip_j=10.0)


def _old_rule(soc: float, waiter: float, can_go_on: bool) -> str:
    """The rule this module replaced (``agent.core._should_release_pad`` until then)."""
    if waiter < 0.08:
        return ("leave" if can_go_on else "swap") if soc >= waiter + 0.10 else "keep"
    return "leave" if soc >= max(0.30, waiter + 0.20) and can_go_on else "keep"


def test_wait_and_charge_times_follow_the_power_balance():
    assert DEMO.wait_s(0.03) == 0.0 and DEMO.wait_s(0.0) == 0.0
    assert DEMO.wait_s(0.30) == pytest.approx(0.27 * 360 / 1.1)
    assert DEMO.charge_s(0.2, 0.8) == pytest.approx(0.6 * 360 / 1.4) and DEMO.charge_s(0.8, 0.2) == 0.0
    assert PadEnergy(360.0, 1.1, 1.0, 0.1, 0.8).charge_s(0.2, 0.3) == math.inf  # a pad weaker than the idle draw


def test_the_neediest_waiter_is_the_lowest_charge_and_an_unheard_one_counts_as_empty():
    assert pads.neediest([Waiter(3, 0.4), Waiter(2, 0.2), Waiter(5, 0.2)]).robot_id == 2  # ties: lower id
    assert pads.neediest([Waiter(3, 0.05), Waiter(4, math.nan)]).robot_id == 4
    assert pads.neediest([]) is None


def test_nobody_waiting_means_keep_the_pad():
    assert pads.holder_decision(_finished(1.0), [], DEMO).action == PadAction.KEEP
    assert pads.holder_decision(_working(0.2, 0.4, 0.3), [], DEMO).action == PadAction.KEEP


def test_a_robot_at_work_charges_to_its_target_unless_the_waiter_cannot_wait_that_long():
    waiter = [Waiter(2, 0.25)]  # 65 s of waiting left
    assert pads.holder_decision(_working(0.46, go_on=0.40, bare=0.30), waiter, DEMO).action == PadAction.LEAVE
    assert pads.holder_decision(_working(0.42, go_on=0.40, bare=0.30, target=0.5), waiter, DEMO).action == PadAction.KEEP
    # the old rule sent it off at its go-on level (it held the lead more): one more trip to the pad later
    assert _old_rule(0.60, 0.30, can_go_on=True) == "leave"
    assert pads.holder_decision(_working(0.60, go_on=0.40, bare=0.30, target=0.7), [Waiter(2, 0.30)],
                                DEMO).action == PadAction.KEEP


def test_a_robot_at_work_gives_up_its_spare_for_a_waiter_about_to_run_flat():
    # the waiter has (0.09 - 0.03) x 360 / 1.1 = 20 s; reaching the go-on level (0.45) would take 30 s
    decision = pads.holder_decision(_working(0.37, go_on=0.45, bare=0.36), [Waiter(2, 0.09)], DEMO)
    assert decision.action == PadAction.LEAVE and decision.waiter.robot_id == 2
    assert _old_rule(0.37, 0.09, can_go_on=False) == "keep"  # the old rule let it run flat here


def test_a_swap_only_for_a_waiter_about_to_run_flat_and_only_with_the_lead():
    holder = _working(0.20, go_on=0.45, bare=0.35)
    assert pads.holder_decision(holder, [Waiter(2, 0.06)], DEMO).action == PadAction.SWAP
    assert pads.holder_decision(holder, [Waiter(2, 0.12)], DEMO).action == PadAction.KEEP  # 27 s left: not yet
    assert pads.holder_decision(_working(0.14, go_on=0.45, bare=0.35), [Waiter(2, 0.06)], DEMO).action == PadAction.KEEP


def test_the_robot_that_received_a_pad_by_a_swap_does_not_hand_it_straight_back():
    # A (0.20) gave the pad to B (0.06); some 35 s later B holds 0.19 and A has fallen to 0.07.
    # The old rule swaps back (A is below 8 %, B holds 10 % more); B needs 0.21 to do its next item,
    # 5 s of charging, and A can wait 13 s: B stays, then leaves for work.
    b = _working(0.19, go_on=0.31, bare=0.21, robot_id=2)
    assert _old_rule(0.19, 0.07, can_go_on=False) == "swap"
    assert pads.holder_decision(b, [Waiter(1, 0.07)], DEMO).action == PadAction.KEEP
    assert pads.holder_decision(_working(0.22, go_on=0.31, bare=0.21, robot_id=2), [Waiter(1, 0.06)],
                                DEMO).action == PadAction.LEAVE


def _play_pair(rule: str, holder: dict, waiter: dict, step_s: float = 0.5, horizon_s: float = 1500.0) -> dict:
    """Two robots at one pad, second by second: the holder gains pad power less its idle draw, the
    waiter loses its idle draw, a swap costs both a hand-over. Ends when one leaves for work or a
    robot's charge reaches zero."""
    holder, waiter = dict(holder), dict(waiter)
    gain, drain = (DEMO.pad_w - DEMO.idle_w) / DEMO.capacity_j, DEMO.idle_w / DEMO.capacity_j
    swaps, time_s = 0, 0.0
    while time_s < horizon_s:
        if rule == "old":
            action = _old_rule(holder["soc"], waiter["soc"], holder["soc"] >= holder["go_on"])
            if action == "keep" and holder["soc"] >= holder["target"]:
                action = "leave"  # charged to its target
        else:
            me = _working(holder["soc"], holder["go_on"], holder["bare"], holder["target"], holder["id"])
            action = pads.holder_decision(me, [Waiter(waiter["id"], waiter["soc"])], DEMO).action.value
            if action == "keep" and holder["soc"] >= holder["target"]:
                action = "leave"
        if action == "leave":
            return {"swaps": swaps, "time_s": time_s, "flat": False, "left": holder["id"]}
        if action == "swap":
            swaps += 1
            for robot in (holder, waiter):
                robot["soc"] -= drain * pads.HANDOVER_S
            holder, waiter = waiter, holder
            time_s += pads.HANDOVER_S
        else:
            holder["soc"] += gain * step_s
            waiter["soc"] -= drain * step_s
            time_s += step_s
        if min(holder["soc"], waiter["soc"]) <= 0.0:
            return {"swaps": swaps, "time_s": time_s, "flat": True, "left": None}
    return {"swaps": swaps, "time_s": time_s, "flat": False, "left": None}


def test_a_pair_that_ping_pongs_under_the_old_rule_hands_over_at_most_twice_and_gets_back_to_work():
    # seed 4's pair at dock-west: robot 2 charging (32 %), robot 1 arriving at 7 %; each can do its next
    # item from about 40 % (with the comfort spare about 10 % more). Neither can wait for the other to
    # be able to go on, so the pad must change hands; the old rule did it five times in eight minutes
    # (as in the demo), the new one once each way, and the pair is back at work in a third of the time.
    r2 = {"id": 2, "soc": 0.32, "go_on": 0.50, "bare": 0.40, "target": 0.64}
    r1 = {"id": 1, "soc": 0.07, "go_on": 0.48, "bare": 0.38, "target": 0.51}
    old, new = _play_pair("old", r2, r1), _play_pair("new", r2, r1)
    assert old["swaps"] >= 4 and not old["flat"], old
    assert new["swaps"] <= 2 and not new["flat"] and new["left"] is not None, new
    assert new["time_s"] < old["time_s"] / 2


def test_a_finished_robot_low_on_charge_is_not_sent_off_its_pad():
    # the old rule: a finished robot on a pad left it for any waiting robot, whatever it held, and parked
    # until it had to charge again (then queued low behind that robot's whole charge)
    assert pads.holder_decision(_finished(0.30), [Waiter(2, 0.60)], DEMO).action == PadAction.KEEP
    # nor for a lower one it could not outwait (it would keep 0.17 to let a 0.10 robot charge up to it)
    assert pads.holder_decision(_finished(0.15), [Waiter(2, 0.10)], DEMO).action == PadAction.KEEP
    # nor by a robot about to run flat, while it holds less than the swap lead more
    assert pads.holder_decision(_finished(0.12), [Waiter(2, 0.05)], DEMO).action == PadAction.KEEP


def test_a_finished_robot_gives_way_while_it_can_outwait_the_robot_it_lets_on():
    holder, waiter = _finished(0.45), Waiter(2, 0.20)
    assert pads.holder_decision(holder, [waiter], DEMO).action == PadAction.LEAVE
    keep = DEMO.keep_frac(0.20, 0.45, holder.trip_j)
    assert keep <= 0.45 and DEMO.wait_s(0.45) > DEMO.charge_s(0.20, 0.45) + pads.HANDOVER_S
    assert pads.holder_decision(_finished(0.95), [Waiter(2, 0.70)], DEMO).action == PadAction.LEAVE  # the lead
    assert pads.holder_decision(_finished(0.85), [Waiter(2, 0.70)], DEMO).action == PadAction.KEEP


def test_a_robot_on_the_pad_leaves_for_work_rather_than_let_a_waiting_robot_run_flat():
    # the waiter (a finished robot, perhaps) has (0.20 - 0.03) x 360 / 1.1 = 56 s; our charge to the
    # target would take 116 s: we go on now (we can), though we hold less than the lead more
    assert _old_rule(0.35, 0.20, can_go_on=True) == "keep"
    assert pads.holder_decision(_working(0.35, go_on=0.33, bare=0.25), [Waiter(2, 0.20)], DEMO).action == PadAction.LEAVE


def test_a_waiter_about_to_run_flat_gets_the_pad_from_a_finished_robot():
    decision = pads.holder_decision(_finished(0.40), [Waiter(2, 0.06)], DEMO)
    assert decision.action == PadAction.LEAVE and decision.waiter.robot_id == 2  # it can outwait it
    decision = pads.holder_decision(_finished(0.30), [Waiter(2, 0.06)], DEMO)
    assert decision.action == PadAction.SWAP and decision.waiter.robot_id == 2  # it cannot: its turn comes back


def test_a_finished_robot_charges_early_enough_to_outwait_one_whole_charge_ahead():
    # it goes to charge holding the reserve plus queue_reserve_j (plus the way); waiting behind a robot that
    # charges from the reserve to the target, it still holds the reserve when its turn comes
    start = DEMO.reserve_frac + DEMO.queue_reserve_j() / DEMO.capacity_j
    ahead_s = DEMO.charge_s(DEMO.reserve_frac, DEMO.target_frac)
    left = start - ahead_s * DEMO.idle_w / DEMO.capacity_j
    assert left == pytest.approx(DEMO.reserve_frac)
    assert DEMO.wait_s(start) > ahead_s + pads.HANDOVER_S


def test_a_free_pad_goes_to_the_neediest_robot_near_it():
    assert pads.my_turn(3, 0.20, [Waiter(2, 0.30), Waiter(4, 0.25)])
    assert not pads.my_turn(3, 0.20, [Waiter(2, 0.20)])  # a tie: the lower id
    assert not pads.my_turn(3, 0.20, [Waiter(5, math.nan)])  # not heard: it may be empty
    assert pads.my_turn(3, 0.20, [])


def test_a_robot_on_a_pad_holding_the_lead_more_will_make_way():
    assert pads.will_make_way(0.30, 0.90) and not pads.will_make_way(0.30, 0.45)
    assert not pads.will_make_way(0.30, math.nan)  # nobody there we have heard


def test_who_goes_to_another_free_pad_instead_of_queueing():
    assert pads.divert_worthwhile(0.30, 0.35, finished=False, gave_it_up=False)
    assert not pads.divert_worthwhile(0.30, 0.60, finished=False, gave_it_up=False)  # it will make way soon
    assert pads.divert_worthwhile(0.30, 0.60, finished=False, gave_it_up=True)
    assert not pads.divert_worthwhile(0.30, 0.10, finished=True, gave_it_up=True)  # it can outwait the holder


# -- one real run ----------------------------------------------------------------------------------


def _truth_min_soc(path, robot_id: int) -> float:
    with open(path, "rb") as stream:
        return min(json.loads(m.data)["soc_frac"] for _, _, m in make_reader(stream).iter_messages(
            topics=[f"/truth/battery/{robot_id}"]))


def _events(path) -> list[dict]:
    with open(path, "rb") as stream:
        return [json.loads(m.data) for _, _, m in make_reader(stream).iter_messages(topics=["/truth/events"])]


def test_a_finished_robot_low_on_charge_is_not_sent_off_its_pad_by_a_robot_that_can_wait(tmp_path):
    """Robot 2, armed with nothing to do, sits on the only pad at 5 %; robot 1, armed with nothing to
    do at 34 %, comes to charge and waits at the standoff. The old rule sent robot 2 off as robot 1
    came (it made way for it, at under 10 %), to queue again near flat. Now it keeps the pad until it
    holds the lead and what it keeps for itself, then gives way once; nobody comes near flat."""
    robots = [{"id": 1, "start": {"x_m": 0.55, "y_m": 0.35, "yaw_deg": 180}, "home_charger": "pad",
               "battery_wh": 0.1, "soc_frac": 0.34},
              {"id": 2, "start": {"x_m": 0.12, "y_m": 0.12, "yaw_deg": 0}, "home_charger": "pad",
               "battery_wh": 0.1, "soc_frac": 0.05}]
    scenario = scenario_file(tmp_path, people=[], clutter=[], tasks=[], drop_zones=[], tariff=None,
                             **{"name": "one-pad", "arena": {"width_m": 1.0, "height_m": 0.8}, "obstacles": [],
                                "chargers": [{"id": "pad", "pose": {"x_m": 0.12, "y_m": 0.12}, "power_w": 2.5}],
                                "robots": robots})
    fleet = Fleet(tmp_path, scenario, [1, 2])
    try:
        for rid in (2, 1):
            fleet.ground.arm(rid)
        deadline = time.monotonic() + 150
        while time.monotonic() < deadline and not any("docked" in t for t in fleet.texts(1)):
            time.sleep(0.5)
        texts = {rid: fleet.texts(rid) for rid in (1, 2)}
        report = fleet.report()
    finally:
        fleet.close()
    assert any("docked" in t for t in texts[1]), texts
    events = _events(tmp_path / "twin" / "truth.mcap")
    stops = [e for e in events if e["kind"] == "charge_stop" and e["robot_id"] == 2]
    starts = [e for e in events if e["kind"] == "charge_start" and e["robot_id"] == 1]
    assert stops and starts, events
    # under the old rule robot 2 left within seconds of robot 1 stopping at the standoff (about 5 s in)
    assert stops[0]["time_s"] > 30.0, stops
    handovers = [t for t in texts[2] if t.startswith("giving pad")]
    assert len(handovers) == 1, texts[2]
    assert report["battery_depletions"] == 0
    assert min(_truth_min_soc(tmp_path / "twin" / "truth.mcap", rid) for rid in (1, 2)) > 0.04
