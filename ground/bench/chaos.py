"""``python -m ground bench chaos``: faults injected into real fleet runs, judged by the twin.

Each fault is injected into a 3-robot ``warehouse`` run (twin, one agent process per robot,
the ground; 0.1 Wh batteries so that robots charge), once per seed, next to a clean run of
the same seed (the baseline every figure is measured against):

| fault | what is done | recovered when |
| --- | --- | --- |
| ``agent_kill`` | ``kill -9`` robot 2's agent once a third of the plan's items are behind the fleet, start it again with the same command 1 s later | robot 2 is armed and in a mission state again (or its share is done) |
| ``ground_kill`` | the ground is ``ground run`` in its own process; ``kill -9`` it at a third, start it again with the same run folder 1 s later | the plan file records progress again |
| ``twin_kill`` | ``kill -9`` the twin at a third, start a new one on the same bridge ports 2 s later (a new world: robots at their start poses; its truth is added to the first twin's salvaged truth) | no robot reports a lost bridge any more |
| ``lossy20`` | the fleet link through ``ground.station.netem`` at 20 % drop, 5 % duplicates, 5 % reordering | (no single fault moment) |
| ``replay`` | a genuine signed ``ARM`` and ``MISSION_START`` captured off the wire, the agent ``kill -9``-ed and restarted, the captured packets sent again | |

Figures (stable names): ``chaos_tasks_lost`` (over faulted runs: tasks the clean run of the
seed does that the faulted one does not, by the twin's count), ``chaos_items_redone``
(mission items an agent reported reached twice within one mission, from the agents' own
MCAP logs; a chunk lost in a crash can only hide a redo, never invent one; the twin kill's
are counted apart as ``twin_restart_items_redone``: a new world puts a carried load back at
its pick-up, and fetching it again is the right thing to do),
``chaos_false_failures`` (runs that exit non-zero while the twin counts every task done),
``chaos_replays_accepted`` (replayed packets the agent acted on), ``chaos_depletions``
(the twin's, over faulted runs), ``chaos_recovery_s_p50`` / ``_max`` (wall seconds from
the fault to recovery), ``lossy20_energy_over_clean`` (median over seeds of the twin's
energy, lossy over clean) beside ``clean_repeat_energy_over_clean`` (the same clean run twice:
fleet runs are not bit-reproducible yet, so this is the noise floor), and a soak of consecutive 5-robot demos: ``soak_all_done_frac``,
``soak_depletions``, ``soak_pad_handovers_max`` (the most pad hand-overs one agent made in
one run). Goals: the first five 0, ``lossy20_energy_over_clean`` <= 1.2,
``soak_all_done_frac`` = 1.0. ``--quick``: seed 0, 2 robots, 3 tasks, the agent kill, the
lossy link and the replay, no soak (about a minute).

Every run's folder is kept under ``runs/bench-chaos/`` for replay (``ground replay``).
Samples are runs (faulted runs, clean runs, seeds, replayed packets, recoveries, soak runs,
as each figure counts them); what the suite ran with (seeds, faults, robots, tasks) is in
the JSON's ``meta.settings``.
"""

from __future__ import annotations

import json
import os
import select
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from models.fleet import MISSION_MODES, AgentMode
from models.mavlink_io import mavlink
from models.scenario import load_scenario
from models.signing import SigningKey

from ground.bench.result import BenchResult
from ground.station.fleet_link import FleetLink, FleetLinkError
from ground.station.supervisor import FleetSupervisor, new_plan_file
from ground.station.procs import ROOT, FleetProcesses, ProcessError
from ground.replay.read import read_recording

SEEDS = (0, 1, 2, 3, 4)
FAULTS = ("agent_kill", "ground_kill", "twin_kill", "lossy20")
LOSSY = "drop=0.2,duplicate=0.05,reorder=0.05"
OUT_DIR = Path("runs") / "bench-chaos"
RUN_WALL_LIMIT_S = 300.0
SOAK_RUNS = 20


@dataclass
class Run:
    fault: str
    seed: int
    exit_code: int = 0
    tasks_done: set = field(default_factory=set)
    tasks_total: int = 0
    depletions: int = 0
    energy_j: float = 0.0
    redone: int = 0
    recovery_s: float | None = None
    error: str = ""
    out: str = ""


def _free_base_port(count: int) -> int:
    """A base port with ``count`` free consecutive UDP ports on 127.0.0.1 (for a twin restarted on the same ports)."""
    for _ in range(200):
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
            probe.bind(("127.0.0.1", 0))
            base = probe.getsockname()[1]
        if base + count > 65535:
            continue
        sockets = []
        try:
            for port in range(base, base + count):
                s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
                sockets.append(s)
                s.bind(("127.0.0.1", port))
            return base
        except OSError:
            continue
        finally:
            for s in sockets:
                s.close()
    raise ProcessError("no block of free UDP ports found")


def _redone(out: Path, robot_ids: list[int]) -> int:
    """Items reported reached twice within one mission, from each agent's logs (restart logs included)."""
    total = 0
    for rid in robot_ids:
        messages = []
        for path in sorted(out.glob(f"agent-{rid}*.mcap")):
            messages += read_recording(path).messages
        messages.sort(key=lambda m: m.log_time_ns)
        seen: set = set()
        mission_id = 0
        for m in messages:  # in log order per file; a restart log starts where the crashed one stopped
            if m.topic == "/mavlink/tx/MISSION_CURRENT":
                mission_id = m.json().get("mission_id", mission_id)
            elif m.topic == "/mavlink/tx/MISSION_ITEM_REACHED":
                key = (mission_id, m.json()["seq"])
                total += key in seen
                seen.add(key)
    return total


def _truth(out: Path, twins: list[str]) -> tuple[set, int, float]:
    """Tasks done, depletions and energy by the twins' truth: the last twin's report, and before it what each
    earlier (killed) twin's event journal recorded."""
    done, depletions, energy = set(), 0, 0.0
    for name in twins:
        report = out / name / "report.json"
        if report.exists():
            data = json.loads(report.read_text())
            done |= set(data["tasks_done"])
            depletions += data["battery_depletions"]
            energy += data["energy_j"]
            continue
        journal = out / name / "events.jsonl"  # written as events happen: a killed twin keeps them all
        if journal.exists():
            for line in journal.read_text().splitlines():
                try:
                    event = json.loads(line)
                except ValueError:
                    continue  # a line cut by the kill
                if event["kind"] == "task_done":
                    done.add(event["other"])
                depletions += event["kind"] == "depleted"
    return done, depletions, energy


def _prepare(out: Path, seed: int, robots: int, tasks: int | None):
    from ground.station.demo import _demo_scenario
    from ground.station.dispatch import plan_fleet

    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    scenario_path = _demo_scenario("warehouse", robots, 0.1, out, tasks)
    scenario = load_scenario(scenario_path)
    key_path = out / "fleet.key"
    SigningKey.generate().save(key_path)
    plan = plan_fleet(scenario, "mopfoa", 2000, seed)
    return scenario_path, scenario, key_path, plan


def _in_process_run(fault: str, seed: int, out: Path, robots: int, tasks: int | None) -> Run:
    """A fleet run with the ground in this process; ``fault`` injected at a third of the plan."""
    scenario_path, scenario, key_path, plan = _prepare(out, seed, robots, tasks)
    robot_ids = [r.id for r in scenario.robots]
    plan_file = new_plan_file(out / "plan.json", scenario.name, plan, robot_ids, {"seed": seed})
    total_items = sum(len(p.items) for p in plan_file.robots.values())
    run = Run(fault, seed, tasks_total=len(scenario.tasks), out=str(out))
    twins = ["twin"]
    proxy = None
    lines: list[str] = []
    with FleetLink(SigningKey.load(key_path), host="127.0.0.1", port=0) as link:
        gcs_port = link.port
        if fault == "lossy20":
            from ground.station.demo import parse_netem
            from ground.station.netem import NetemProxy

            impairment, netem_seed = parse_netem(LOSSY)
            proxy = NetemProxy(("127.0.0.1", link.port), impairment, seed + netem_seed)
            gcs_port = proxy.port
        procs = FleetProcesses(str(scenario_path), robot_ids, gcs_port, key_path, out,
                               agent_args={rid: ["--join-when-armed"] for rid in robot_ids},
                               twin_args=["--seed", str(seed)],
                               bridge_port=_free_base_port(len(robot_ids)) if fault == "twin_kill" else 0)
        try:
            procs.start()
            link.wait_for_robots(robot_ids, timeout_s=60)
            supervisor = FleetSupervisor(link, plan_file, say=lines.append)
            injected_s = None
            victim = robot_ids[1] if len(robot_ids) > 1 else robot_ids[0]  # whose agent agent_kill kills
            restarted_seen = False  # the restarted agent's own (disarmed) heartbeat was heard
            deadline = time.monotonic() + RUN_WALL_LIMIT_S
            ok = False
            while time.monotonic() < deadline:
                if injected_s is None or run.recovery_s is not None:
                    procs.check()
                if injected_s is not None and fault == "agent_kill" and not link.status(victim).armed:
                    restarted_seen = True
                supervisor.step()
                if supervisor.all_done():
                    ok = True
                    break
                if any(link.status(r).mode == AgentMode.DEPLETED for r in robot_ids if r in link.robots):
                    break
                passed = sum(p.passed for p in plan_file.robots.values())
                if injected_s is None and fault in ("agent_kill", "twin_kill") and passed * 3 >= total_items:
                    injected_s = time.monotonic()
                    if fault == "agent_kill":
                        procs.kill_agent(victim)
                        time.sleep(1.0)
                        procs.start_agent(victim)
                    else:
                        procs.kill_twin()
                        time.sleep(2.0)
                        procs.restart_twin("twin-2")
                        twins.append("twin-2")
                if injected_s is not None and run.recovery_s is None and time.monotonic() - injected_s > 1.5:
                    if fault == "agent_kill":
                        s = link.status(victim)
                        back = restarted_seen and s.armed and s.mode in MISSION_MODES and not s.lost
                    else:
                        back = all(link.status(r).mode != AgentMode.BRIDGE_LOST for r in robot_ids)
                    if back:
                        run.recovery_s = round(time.monotonic() - injected_s, 2)
                time.sleep(0.1)
            run.exit_code = 0 if ok else 1
        except (ProcessError, FleetLinkError) as error:
            run.exit_code, run.error = 3, str(error)
        finally:
            procs.stop()
            if proxy is not None:
                proxy.close()
    (out / "ground.log").write_text("\n".join(lines) + "\n")
    run.tasks_done, run.depletions, run.energy_j = _truth(out, twins)
    if run.depletions:
        run.exit_code = run.exit_code or 1
    run.redone = _redone(out, robot_ids)
    return run


def _ground_kill_run(seed: int, out: Path, robots: int, tasks: int | None) -> Run:
    """The ground as ``python -m ground run`` in its own process, killed at a third and started again."""
    scenario_path, scenario, key_path, plan = _prepare(out, seed, robots, tasks)
    robot_ids = [r.id for r in scenario.robots]
    ground_out = out / "ground"
    ground_out.mkdir()
    plan_file = new_plan_file(ground_out / "plan.json", scenario.name, plan, robot_ids, {"seed": seed})
    total_items = sum(len(p.items) for p in plan_file.robots.values())
    run = Run("ground_kill", seed, tasks_total=len(scenario.tasks), out=str(out))
    port = _free_base_port(1)
    command = [sys.executable, "-m", "ground", "run", "--scenario", str(scenario_path), "--key", str(key_path),
               "--host", "127.0.0.1", "--port", str(port), "--robot-ids", ",".join(map(str, robot_ids)),
               "--out", str(ground_out), "--wall-timeout-s", str(RUN_WALL_LIMIT_S)]
    procs = FleetProcesses(str(scenario_path), robot_ids, port, key_path, out, twin_args=["--seed", str(seed)],
                           agent_args={rid: ["--join-when-armed"] for rid in robot_ids})
    ground = None

    def passed() -> int:
        try:
            return sum(r["passed"] for r in json.loads((ground_out / "plan.json").read_text())["robots"].values())
        except (OSError, ValueError, KeyError):
            return -1

    try:
        procs.start()
        env = procs._env()
        ground = subprocess.Popen(command, cwd=ROOT, env=env, stdout=open(out / "ground-1.log", "w"), stderr=subprocess.STDOUT)
        deadline = time.monotonic() + RUN_WALL_LIMIT_S
        while passed() * 3 < total_items and ground.poll() is None and time.monotonic() < deadline:
            procs.check()
            time.sleep(0.1)
        if ground.poll() is None:
            ground.send_signal(signal.SIGKILL)
            ground.wait(timeout=10)
            killed_s, at = time.monotonic(), passed()
            time.sleep(1.0)
            ground = subprocess.Popen(command, cwd=ROOT, env=env, stdout=open(out / "ground-2.log", "w"),
                                      stderr=subprocess.STDOUT)
            while ground.poll() is None and time.monotonic() < deadline:
                procs.check()
                if run.recovery_s is None and passed() > at:
                    run.recovery_s = round(time.monotonic() - killed_s, 2)
                time.sleep(0.1)
        run.exit_code = ground.wait(timeout=max(1.0, deadline - time.monotonic()))
    except (ProcessError, subprocess.TimeoutExpired) as error:
        run.exit_code, run.error = 3, str(error)
    finally:
        if ground is not None and ground.poll() is None:
            ground.kill()
        procs.stop()
    run.tasks_done, run.depletions, run.energy_j = _truth(out, ["twin"])
    run.redone = _redone(out, robot_ids)
    return run


def _replay_attack(out: Path) -> tuple[int, int, int]:
    """(replayed packets the agent acted on, packets replayed, of them answered when genuine): a signed ARM and
    MISSION_START captured, the agent killed and restarted, the packets sent again. Acting = an ACCEPTED ACK or an
    armed heartbeat. The third figure shows the attack is real: the captured packets were accepted the first time."""
    from models.mavlink_io import MavCodec, UdpEndpoint, UdpUrl

    shutil.rmtree(out, ignore_errors=True)
    out.mkdir(parents=True)
    key_path = out / "fleet.key"
    SigningKey.generate().save(key_path)
    key = SigningKey.load(key_path)
    gcs = UdpEndpoint(UdpUrl("in", "127.0.0.1", 0))
    codec = MavCodec(255, mavlink.MAV_COMP_ID_MISSIONPLANNER, key, link_id=0)
    command = [sys.executable, "-m", "agent", "--id", "1", "--scenario", "warehouse", "--bridge", "none",
               "--gcs", f"udpout:127.0.0.1:{gcs.local_port}", "--key", str(key_path), "--log", "none",
               "--failsafe", "off"]
    env = dict(os.environ, PYTHONPATH=str(ROOT))

    def start():
        return subprocess.Popen(command, cwd=ROOT, env=env, stdout=subprocess.DEVNULL, stderr=open(out / "agent.log", "a"))

    def wait_for(predicate, timeout_s: float):
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            select.select([gcs], [], [], 0.1)
            for data, address in gcs.recv_all():
                for message in codec.parse(data):
                    result = predicate(message, address)
                    if result is not None:
                        return result
        return None

    agent = start()
    captured: list[bytes] = []
    acted = answered = 0
    try:
        address = wait_for(lambda m, a: a if m.get_type() == "HEARTBEAT" else None, 60)
        if address is None:
            raise ProcessError(f"the agent did not come up: see {out / 'agent.log'}")
        for cmd, p1 in ((mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0), (mavlink.MAV_CMD_MISSION_START, 0.0)):
            data = codec.pack(mavlink.MAVLink_command_long_message(1, 1, cmd, 0, p1, 0, 0, 0, 0, 0, 0))
            captured.append(data)
            gcs.send(data, address)
            answered += wait_for(lambda m, a: True if m.get_type() == "COMMAND_ACK" else None, 5) is not None
        agent.kill()
        agent.wait(timeout=10)
        agent = start()
        address = wait_for(lambda m, a: a if m.get_type() == "HEARTBEAT" else None, 60)
        for data in captured:
            gcs.send(data, address)
            answer = wait_for(lambda m, a: m if m.get_type() == "COMMAND_ACK" or (
                m.get_type() == "HEARTBEAT" and m.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED) else None, 2.0)
            if answer is not None and (answer.get_type() == "HEARTBEAT" or answer.result == mavlink.MAV_RESULT_ACCEPTED):
                acted += 1
    finally:
        agent.kill()
        agent.wait(timeout=10)
        codec.close()
        gcs.close()
    return acted, len(captured), answered


def _soak(runs: int) -> BenchResult:
    from ground.station.demo import DemoConfig, run_demo

    done, depletions, handovers = 0, 0, 0
    for i in range(runs):
        out = OUT_DIR / f"soak-{i}"
        shutil.rmtree(out, ignore_errors=True)
        result = run_demo(DemoConfig(robots=5, seed=100 + i, out=out, plots=False, live_view=False))
        summary = result.summary or {}
        done += result.exit_code == 0
        depletions += summary.get("battery_depletions", 0) or 0
        for stats in out.glob("agent-*.json"):
            handovers = max(handovers, json.loads(stats.read_text()).get("pad_releases", 0))
        print(f"bench chaos: soak {i + 1}/{runs}: exit {result.exit_code}, tasks {summary.get('tasks_completed')}/"
              f"{summary.get('tasks_total')}, depletions {summary.get('battery_depletions')}", flush=True)
    figures = {"soak_runs": runs, "soak_all_done_frac": round(done / runs, 4), "soak_depletions": depletions,
               "soak_pad_handovers_max": handovers}
    return BenchResult(figures, samples=dict.fromkeys(("soak_all_done_frac", "soak_depletions", "soak_pad_handovers_max"),
                                                      runs))


def run(quick: bool = False) -> BenchResult:
    seeds, faults, robots, tasks = ((0,), ("agent_kill", "lossy20"), 2, 3) if quick else (SEEDS, FAULTS, 3, None)
    rows: list[Run] = []
    clean: dict[int, Run] = {}
    repeat: dict[int, Run] = {}
    for seed in seeds:
        clean[seed] = _in_process_run("clean", seed, OUT_DIR / f"clean-{seed}", robots, tasks)
        rows.append(clean[seed])
        # the same clean run again: fleet runs are not yet reproducible (timing decides when a message lands), so
        # this is the noise floor every faulted figure has to be read against
        repeat[seed] = _in_process_run("clean_repeat", seed, OUT_DIR / f"clean-repeat-{seed}", robots, tasks)
        for fault in faults:
            out = OUT_DIR / f"{fault}-{seed}"
            run_ = _ground_kill_run(seed, out, robots, tasks) if fault == "ground_kill" else \
                _in_process_run(fault, seed, out, robots, tasks)
            rows.append(run_)
        for r in [repeat[seed]] + rows[-len(faults) - 1:]:
            print(f"bench chaos: seed {seed} {r.fault:<11} exit {r.exit_code} tasks {len(r.tasks_done)}/{r.tasks_total} "
                  f"depletions {r.depletions} redone {r.redone} recovery {r.recovery_s} s energy {r.energy_j:.0f} J"
                  f"{' error ' + r.error if r.error else ''}", flush=True)
    faulted = [r for r in rows if r.fault != "clean"]
    recoveries = sorted(r.recovery_s for r in faulted if r.recovery_s is not None)
    acted, replayed, answered = _replay_attack(OUT_DIR / "replay")
    lossy = [r.energy_j / clean[r.seed].energy_j for r in faulted if r.fault == "lossy20" and clean[r.seed].energy_j > 0]
    figures: dict = {
        "chaos_tasks_lost": sum(len(clean[r.seed].tasks_done - r.tasks_done) for r in faulted),
        "chaos_items_redone": sum(r.redone for r in faulted if r.fault != "twin_kill"),
        # a restarted twin is a new world: a load a robot carried is back at its pick-up and is fetched again
        "twin_restart_items_redone": sum(r.redone for r in faulted if r.fault == "twin_kill"),
        "chaos_false_failures": sum(1 for r in rows if r.exit_code != 0 and len(r.tasks_done) == r.tasks_total),
        "chaos_replays_accepted": acted,
        "chaos_replays_tried": replayed,
        "chaos_replays_answered_when_genuine": answered,
        "chaos_depletions": sum(r.depletions for r in faulted),
        "chaos_recovery_s_p50": statistics.median(recoveries) if recoveries else None,
        "chaos_recovery_s_max": max(recoveries) if recoveries else None,
        "chaos_recovery_samples": len(recoveries),
        "lossy20_energy_over_clean": round(statistics.median(lossy), 3) if lossy else None,
        "clean_all_done_frac": round(statistics.fmean(r.exit_code == 0 for r in clean.values()), 4),
        "clean_repeat_energy_over_clean": round(statistics.median(
            repeat[s].energy_j / clean[s].energy_j for s in seeds if clean[s].energy_j > 0), 3),
        "clean_repeat_tasks_differ": sum(len(clean[s].tasks_done ^ repeat[s].tasks_done) for s in seeds),
        "runs": [{k: (sorted(v) if isinstance(v, set) else v) for k, v in vars(r).items()}
                 for r in rows + list(repeat.values())],
    }
    energy_seeds = sum(1 for s in seeds if clean[s].energy_j > 0)
    result = BenchResult(figures, settings={"seeds": list(seeds), "faults": list(faults), "robots": robots, "tasks": tasks})
    result.samples.update({
        "chaos_tasks_lost": len(faulted), "chaos_depletions": len(faulted),
        "chaos_items_redone": sum(1 for r in faulted if r.fault != "twin_kill"),
        "twin_restart_items_redone": sum(1 for r in faulted if r.fault == "twin_kill"),
        "chaos_false_failures": len(rows), "chaos_replays_accepted": replayed,
        "chaos_recovery_s_p50": len(recoveries), "chaos_recovery_s_max": len(recoveries),
        "lossy20_energy_over_clean": len(lossy), "clean_all_done_frac": len(clean),
        "clean_repeat_energy_over_clean": energy_seeds, "clean_repeat_tasks_differ": len(seeds)})
    # (it was the suite's own "meta" note before the JSON had a meta block)
    result.notes["chaos_recovery_s_p50"] = f"median of {len(recoveries)} recoveries: read the max beside it"
    if not quick and SOAK_RUNS:
        result.update(_soak(SOAK_RUNS))
    figures["goals"] = {"chaos_tasks_lost": 0, "chaos_items_redone": 0, "chaos_false_failures": 0,
                        "chaos_replays_accepted": 0, "chaos_depletions": 0, "lossy20_energy_over_clean": "<= 1.2",
                        "soak_all_done_frac": 1.0}
    print(f"{'figure':<28} value")
    for name in ("chaos_tasks_lost", "chaos_items_redone", "chaos_false_failures", "chaos_replays_accepted",
                 "twin_restart_items_redone", "chaos_depletions", "chaos_recovery_s_p50", "chaos_recovery_s_max", "lossy20_energy_over_clean",
                 "clean_repeat_energy_over_clean",
                 "soak_all_done_frac", "soak_depletions", "soak_pad_handovers_max"):
        if name in figures:
            print(f"{name:<28} {figures[name]}")
    return result
