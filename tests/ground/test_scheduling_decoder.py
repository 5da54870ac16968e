"""The decoder: valid schedules, the reserve kept by recharge insertion, chargers never double-booked."""

from __future__ import annotations

import functools

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from ground.scheduling.decoder import decode_routes, encode_routes, evaluate, schedule_of
from ground.scheduling.instance import generate_instance
from ground.scheduling.recharge import RechargePolicy

FAST = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])


@functools.lru_cache(maxsize=None)
def low_battery_instance(seed: int, n_tasks: int = 14, n_robots: int = 3, low_soc_fraction: float = 1.0):
    """``low_soc_fraction`` of the robots start just above the reserve, so they must recharge."""
    return generate_instance(n_tasks, n_robots, seed, low_soc_fraction=low_soc_fraction)


def lowest_j(plan, stops) -> float:
    return min(min(s.energy_arrive_j, s.energy_start_j, s.energy_end_j) for s in stops) if stops else float("inf")


def keys(inst, seed: int, loaded: bool) -> np.ndarray:
    rng = np.random.default_rng(seed)
    x = rng.random(inst.n_var)
    if loaded:  # pile most tasks on one robot, which then must charge
        x[: inst.n_tasks] = np.where(rng.random(inst.n_tasks) < 0.8, 0.01, x[: inst.n_tasks])
    return x


def test_decoding_assigns_every_task_exactly_once_in_key_order():
    rng = np.random.default_rng(0)
    X = rng.random((50, 2 * 12))
    routes = decode_routes(X, 3)
    for p in range(50):
        tasks = sorted(int(k) for k in routes[p].ravel() if k >= 0)
        assert tasks == list(range(12))
        for r in range(3):
            route = [int(k) for k in routes[p, r] if k >= 0]
            assert all(int(X[p, k] * 3) == r for k in route)
            assert list(X[p, 12 + np.array(route, dtype=int)]) == sorted(X[p, 12 + np.array(route, dtype=int)])


def test_encode_is_the_inverse_of_decode():
    routes = [[3, 0], [], [1, 4, 2]]
    x = encode_routes(routes, 5)
    decoded = decode_routes(x[None, :], 3)[0]
    assert [[int(k) for k in row if k >= 0] for row in decoded] == routes


@FAST
@given(seed=st.integers(0, 6), member=st.integers(0, 10_000), loaded=st.booleans())
def test_schedule_is_valid_and_keeps_the_reserve(seed, member, loaded):
    # one robot in three starts just above the reserve; "loaded" piles tasks on one robot
    inst = low_battery_instance(seed, low_soc_fraction=1 / 3)
    policy = RechargePolicy()
    x = keys(inst, member, loaded)
    schedule = schedule_of(inst, x, policy)
    # each task exactly once; a collect's drop right after its pick-up, in its drop zone
    done = []
    for plan in schedule.plans:
        jobs = [s for s in plan.stops if s.kind != "charge"]
        for i, stop in enumerate(jobs):
            if stop.kind == "task":
                done.append(stop.task)
                if inst.scenario.tasks[stop.task].kind == "collect":
                    drop = jobs[i + 1]
                    assert drop.kind == "drop" and drop.task == stop.task
                    assert drop.node == inst.task_end_node[stop.task]
                    assert drop.arrive_s >= stop.end_s
    assert sorted(done) == list(range(inst.n_tasks))
    # the battery never goes below the reserve at any stop boundary (it only falls in between)
    for plan in schedule.plans:
        reserve_j = policy.reserve_frac * inst.robot_capacity_j[plan.robot]
        assert lowest_j(plan, plan.stops) >= reserve_j - 1e-6
        assert plan.reserve_violation_j == 0.0
    assert schedule.constraints["reserve_violation_j"] == 0.0
    # the vectorised evaluator agrees with the recorded schedule
    ev = evaluate(inst, x[None, :], policy)
    assert np.allclose(ev.F[0], [schedule.objectives[k] for k in ("makespan_s", "path_m", "energy_j", "idle_s")])
    assert np.allclose(ev.G[0], list(schedule.constraints.values()))


@FAST
@given(seed=st.integers(0, 9), member=st.integers(0, 10_000), loaded=st.booleans())
def test_with_every_robot_low_the_reserve_is_missed_only_queueing_at_time_zero(seed, member, loaded):
    """All robots start low: one that needs the charger at once may have to queue behind
    another from time 0 (nothing can avoid that); every later stop keeps the reserve, and a
    miss is reported as a constraint violation, never hidden."""
    inst = low_battery_instance(seed)
    policy = RechargePolicy()
    x = keys(inst, member, loaded)
    schedule = schedule_of(inst, x, policy)
    for plan in schedule.plans:
        reserve_j = policy.reserve_frac * inst.robot_capacity_j[plan.robot]
        later = plan.stops[1:] if plan.stops and plan.stops[0].kind == "charge" else plan.stops
        assert lowest_j(plan, later) >= reserve_j - 1e-6
        if plan.reserve_violation_j > 0:
            first = plan.stops[0]
            assert first.kind == "charge" and first.start_s > first.arrive_s
    ev = evaluate(inst, x[None, :], policy)
    assert ev.G[0, 1] == pytest.approx(schedule.constraints["reserve_violation_j"])


@FAST
@given(seed=st.integers(0, 6), member=st.integers(0, 10_000))
def test_chargers_are_never_double_booked(seed, member):
    inst = low_battery_instance(seed, n_tasks=16, n_robots=4)
    schedule = schedule_of(inst, keys(inst, member, loaded=False))
    for charger in range(inst.n_chargers):
        busy = sorted((s.start_s, s.end_s) for p in schedule.plans for s in p.charge_stops
                      if s.charger == charger and s.end_s > s.start_s)
        for (_, end), (start, _) in zip(busy, busy[1:]):
            assert start >= end - 1e-9


def test_low_robots_do_recharge_and_queue_at_a_shared_charger():
    charges, waits = 0, 0
    for seed in range(7):
        inst = low_battery_instance(seed, n_tasks=16, n_robots=4)
        for member in range(30):
            schedule = schedule_of(inst, keys(inst, member, loaded=False))
            stops = [s for p in schedule.plans for s in p.charge_stops]
            charges += len(stops)
            waits += sum(s.start_s > s.arrive_s + 1e-9 for s in stops)
            for s in stops:  # charged up to the target, within the battery-sparing window or just what is needed
                assert s.energy_end_j > s.energy_start_j
    assert charges > 50
    assert waits > 0


def test_vectorised_and_scalar_evaluators_agree_on_a_population():
    inst = generate_instance(30, 3, 1)
    X = np.random.default_rng(3).random((40, inst.n_var))
    ev = evaluate(inst, X)
    for p in range(0, 40, 5):
        s = schedule_of(inst, X[p])
        assert np.allclose(ev.F[p], list(s.objectives.values()))
        assert np.allclose(ev.G[p], list(s.constraints.values()))


def test_off_peak_slack_is_used_for_charging():
    """With an earliest start ahead and the cheapest tariff, a needed charge runs longer."""
    from dataclasses import replace

    from models.scenario import load_scenario

    from ground.scheduling.instance import Instance

    base = low_battery_instance(2, n_tasks=6, n_robots=1)
    tariff = load_scenario("warehouse").tariff  # 06:00 start: off-peak until 07:00
    tasks = tuple(replace(t, earliest_s=1500.0) if i == 0 else t for i, t in enumerate(base.scenario.tasks))
    plain = Instance.from_scenario(replace(base.scenario, tasks=tasks), base.energy)
    priced = Instance.from_scenario(replace(base.scenario, tasks=tasks, tariff=tariff), base.energy)
    x = encode_routes([list(range(6))], 6)
    a = schedule_of(plain, x).plans[0]
    b = schedule_of(priced, x).plans[0]
    assert a.charge_stops and b.charge_stops
    assert b.charge_stops[0].energy_end_j > a.charge_stops[0].energy_end_j
    assert b.charge_cost > 0 and a.charge_cost == 0
    assert b.charge_stops[0].target_soc_frac <= RechargePolicy().max_soc_frac + 1e-9


def test_bad_vectors_raise():
    from ground.scheduling.errors import SchedulingError

    inst = low_battery_instance(0)
    with pytest.raises(SchedulingError):
        evaluate(inst, np.zeros((2, inst.n_var + 1)))
    with pytest.raises(SchedulingError):
        encode_routes([[0, 1], [1]], 2)
