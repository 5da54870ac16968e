"""``python -m ground demo`` and ``python -m ground run``: the fleet end to end.

``demo`` starts the twin, one agent per robot and the ground station as separate OS
processes (the ground is this process), generates a signing key for the run, schedules
the scenario's tasks with MOPFOA, uploads the missions, arms and starts the robots, shows
a live fleet view, and when every mission is done (or at the timeout) shuts everything
down in order and writes a summary computed from the twin's ground truth, with plots.
A child that dies is reported with the path to its log and the demo exits non-zero.

``run`` is the same ground station attached to a fleet it did not start: the twin and the
agents are started by hand (see the README), possibly on other machines.

The demo shrinks every battery to ``--battery-wh`` (default 0.1 Wh; a real e-puck has
5 Wh) so that charging shows within a few minutes: the schedule then contains charge
stops and the agents' battery managers send robots to charge.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path

import yaml

from models.fleet import AgentMode
from models.scenario import load_scenario
from models.signing import SigningKey

from ground.fleet_link import FleetLink
from ground.procs import FleetProcesses, ProcessError


class FleetView:
    """A live table on a terminal; plain status lines otherwise."""

    def __init__(self, link: FleetLink, robot_ids: list[int], totals: dict[int, int], scenario) -> None:
        self.link, self.robot_ids, self.totals, self.scenario = link, robot_ids, totals, scenario
        self.tty = sys.stdout.isatty()
        self._live = None
        self._last_line = 0.0
        self.warnings: dict[int, str] = {}
        if self.tty:
            from rich.live import Live

            self._live = Live(self._table(), refresh_per_second=4, transient=False)
            self._live.__enter__()

    def _row(self, rid: int) -> list[str]:
        s = self.link.status(rid)
        done = len(s.items_reached)
        charger = ""
        if s.mode in (AgentMode.RETURNING, AgentMode.DOCKING, AgentMode.CHARGING):
            near = min(self.scenario.chargers, key=lambda c: math.dist(c.pose.xy, (s.x_m, s.y_m))) if math.isfinite(s.x_m) else None
            charger = near.id if near else ""
        return [str(rid), s.mode.label + (" (lost)" if s.lost else ""), f"{s.battery_frac:.0%}" if math.isfinite(s.battery_frac) else "?",
                f"{done}/{self.totals.get(rid, 0)}", charger, f"{s.time_boot_ms / 1000:.0f}", self.warnings.get(rid, "")]

    def _table(self):
        from rich.table import Table

        table = Table(title="epuck-fleet", expand=False)
        for name in ("robot", "state", "battery", "items", "charger", "sim s", "last warning"):
            table.add_column(name)
        for rid in self.robot_ids:
            try:
                table.add_row(*self._row(rid))
            except Exception:  # noqa: BLE001 - a robot not heard from yet
                table.add_row(str(rid), "not heard", "", "", "", "", "")
        return table

    def note(self, robot_id: int, text: str) -> None:
        lowered = text.lower()
        if any(word in lowered for word in ("warning", "refused", "fail", "battery", "lost", "emergency", "blocked")):
            self.warnings[robot_id] = text[:60]

    def update(self) -> None:
        if self._live is not None:
            self._live.update(self._table())
        elif time.monotonic() - self._last_line > 5.0:
            self._last_line = time.monotonic()
            print("  ".join(" ".join(self._row(rid)[:5]) for rid in self.robot_ids), flush=True)

    def close(self) -> None:
        if self._live is not None:
            self._live.update(self._table())
            self._live.__exit__(None, None, None)
            self._live = None


def _all_done(link: FleetLink, totals: dict[int, int]) -> bool:
    return all(link.status(rid).mission_done(total) for rid, total in totals.items() if total)


def operate(link: FleetLink, scenario, robot_ids: list[int], plan, timeout_s: float, check=lambda: None,
            view: FleetView | None = None) -> bool:
    """Upload, arm, start; watch until every mission is done. True when all finished."""
    totals = {rid: len(plan.items.get(rid, [])) for rid in robot_ids}
    for rid in robot_ids:
        if totals[rid]:
            link.upload_mission(rid, plan.items[rid])
    for rid in robot_ids:  # robots with nothing to do are armed too, so that they can go and charge when low
        link.arm(rid)
    for rid in robot_ids:
        if totals[rid]:
            link.start_mission(rid)
    view = view or FleetView(link, robot_ids, totals, scenario)
    view.totals = totals
    deadline = time.monotonic() + timeout_s
    try:
        while time.monotonic() < deadline:
            check()
            view.update()
            if _all_done(link, totals):
                return True
            flat = [rid for rid in robot_ids if link.status(rid).mode == AgentMode.DEPLETED]
            if flat:  # a robot must never run flat: no point going on
                print(f"ground: robot{'s' if len(flat) > 1 else ''} {', '.join(map(str, flat))} ran flat; stopping",
                      file=sys.stderr, flush=True)
                return False
            time.sleep(0.1)
        return False
    finally:
        view.close()


def _demo_scenario(name: str, robots: int, battery_wh: float, out: Path, tasks: int | None = None) -> Path:
    scenario = load_scenario(name).with_robots(robots)  # a ScenarioError names the count it has
    document = json.loads(json.dumps(scenario.document))
    document["robots"] = document["robots"][:robots]
    if tasks is not None:
        document["tasks"] = document.get("tasks", [])[:tasks]
    if battery_wh > 0:
        for robot in document["robots"]:
            robot["battery_wh"] = battery_wh
    path = out / "scenario.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    load_scenario(path)
    return path


@dataclass
class DemoConfig:
    scenario: str = "warehouse"  # shipped name or file
    robots: int = 3  # how many of the scenario's robots
    seed: int = 0  # the twin's and the scheduler's
    out: Path | None = None  # run folder; default runs/demo-SCENARIO-TIME
    battery_wh: float = 0.1  # every robot's capacity (0 keeps the scenario's)
    tasks: int | None = None  # only the scenario's first N tasks
    algorithm: str = "mopfoa"
    budget: int = 2000  # scheduler evaluations
    timeout_s: float = 170.0  # wall-clock limit for the missions
    plots: bool = True
    live_view: bool = True  # the fleet view (a live table on a terminal, lines otherwise)


@dataclass
class DemoResult:
    exit_code: int  # 0 every task done and nobody ran flat; 1 not; 3 a process died; 130 interrupted
    out: Path
    summary: dict | None = None
    error: str = ""


def run_demo(config: DemoConfig) -> DemoResult:
    """Start the fleet, schedule, dispatch, watch, shut down, summarise from the twin's truth."""
    from ground.dispatch import plan_fleet
    from ground.summary import build_summary, plot_paths, plot_soc, read_truth

    started = time.monotonic()
    out = config.out or Path("runs") / f"demo-{Path(config.scenario).stem}-{time.strftime('%Y%m%d-%H%M%S')}"
    out.mkdir(parents=True, exist_ok=True)
    key_path = out / "fleet.key"
    key = SigningKey.generate()
    key.save(key_path, overwrite=True)
    key = SigningKey.load(key_path)
    scenario_path = _demo_scenario(config.scenario, config.robots, config.battery_wh, out, config.tasks)
    scenario = load_scenario(scenario_path)
    robot_ids = [r.id for r in scenario.robots]
    print(f"demo: {scenario.name}, {len(robot_ids)} robots, {len(scenario.tasks)} tasks, run folder {out}, "
          f"signing key {key.fingerprint()}", flush=True)
    plan = plan_fleet(scenario, config.algorithm, config.budget, config.seed)
    for line in plan.describe(scenario):
        print("demo: " + line, flush=True)
    ok = False
    exit_code = 0
    error = ""
    with FleetLink(key, host="127.0.0.1", port=0) as link:
        procs = FleetProcesses(str(scenario_path), robot_ids, link.port, key_path, out,
                               twin_args=["--seed", str(config.seed)])
        view = None
        try:
            procs.start()
            link.wait_for_robots(robot_ids, timeout_s=60)
            view = FleetView(link, robot_ids, {}, scenario) if config.live_view else _QuietView()
            link.on_event = lambda rid, text: view.note(rid, text)
            ok = operate(link, scenario, robot_ids, plan, config.timeout_s, procs.check, view)
        except ProcessError as failure:
            error = str(failure)
            print(f"demo: error: {failure}", file=sys.stderr, flush=True)
            exit_code = 3
        except KeyboardInterrupt:
            print("demo: interrupted; shutting down", file=sys.stderr)
            exit_code = 130
        finally:
            if view is not None:
                view.close()
            report = procs.stop()
    if report is None:
        print(f"demo: the twin wrote no report; see {out / 'twin.log'}", file=sys.stderr)
        return DemoResult(exit_code or 3, out, None, error or "no twin report")
    wall = time.monotonic() - started
    truth = out / "twin" / "truth.mcap"
    summary = build_summary(report, truth, {"wall_time_s": round(wall, 2), "missions_finished": ok,
                                            "scheduler": plan.algorithm, "chosen_objectives": plan.front[plan.chosen].tolist()})
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    if config.plots:
        poses, battery = read_truth(truth)
        plot_paths(scenario, poses, out / "paths.png")
        plot_soc(battery, out / "soc.png")
        from ground.scheduling.plotting import plot_front

        plot_front(plan.front, plan.chosen, out / "front.png", title=f"{plan.algorithm} on {scenario.name}")
    print(f"\ntasks {summary['tasks_completed']}/{summary['tasks_total']} (success {summary['success_rate']:.0%}), "
          f"path {summary['path_length_m']:.1f} m, energy {summary['energy_j']:.0f} J, idle {summary['idle_time_s']:.0f} s, "
          f"charged {summary['charge_time_s']:.0f} s ({summary['charge_cost']:.6f} {summary['currency'] or ''}) by robots "
          f"{', '.join(summary['robots_that_charged']) or 'none'}\ncollisions static {summary['collisions_static']} robot "
          f"{summary['collisions_robot']} person {summary['collisions_person']}, depletions {summary['battery_depletions']}, "
          f"sim {summary['sim_time_s']:.0f} s in {wall:.0f} s wall (rtf {report['rtf']})")
    if config.plots:
        print(f"summary {out / 'summary.json'}; plots {out / 'paths.png'}, {out / 'soc.png'}, {out / 'front.png'}")
    if not exit_code and summary["battery_depletions"]:
        print(f"demo: {summary['battery_depletions']} battery depletion(s): a robot must never run flat", file=sys.stderr)
        exit_code = 1
    if not exit_code and (not ok or summary["tasks_completed"] < summary["tasks_total"]):
        print(f"demo: {summary['tasks_completed']} of {summary['tasks_total']} tasks done by the twin's account"
              + ("" if ok else "; the missions did not finish in time"), file=sys.stderr)
        exit_code = 1
    return DemoResult(exit_code, out, summary, error)


class _QuietView:
    def note(self, robot_id: int, text: str) -> None:
        pass

    def update(self) -> None:
        pass

    def close(self) -> None:
        pass


def demo(argv: list[str]) -> int:
    defaults = DemoConfig()
    parser = argparse.ArgumentParser(prog="python -m ground demo", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--scenario", default=defaults.scenario, help="shipped name or file (default: %(default)s)")
    parser.add_argument("--robots", type=int, default=defaults.robots, help="how many of the scenario's robots (default: %(default)s)")
    parser.add_argument("--seed", type=int, default=defaults.seed, help="seed of the twin and the scheduler (default: %(default)s)")
    parser.add_argument("--out", type=Path, default=None, help="run folder (default: runs/demo-SCENARIO-TIME)")
    parser.add_argument("--battery-wh", type=float, default=defaults.battery_wh,
                        help="battery capacity for every robot, to see charging in minutes; 0 keeps the scenario's "
                             "(default: %(default)s)")
    parser.add_argument("--tasks", type=int, default=None, help="only the scenario's first N tasks (default: all)")
    parser.add_argument("--algorithm", default=defaults.algorithm, help="scheduler (default: %(default)s)")
    parser.add_argument("--budget", type=int, default=defaults.budget, help="scheduler evaluations (default: %(default)s)")
    parser.add_argument("--timeout-s", type=float, default=defaults.timeout_s,
                        help="wall-clock limit for the missions (default: %(default)s)")
    parser.add_argument("--no-plots", action="store_true", help="skip the PNG plots")
    args = parser.parse_args(argv)
    if args.robots < 1 or (args.tasks is not None and args.tasks < 1):
        parser.error("--robots and --tasks must be at least 1")
    result = run_demo(DemoConfig(args.scenario, args.robots, args.seed, args.out, args.battery_wh, args.tasks,
                                 args.algorithm, args.budget, args.timeout_s, plots=not args.no_plots))
    return result.exit_code


def run(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="python -m ground run",
                                     description="Attach the ground station to a running fleet (twin and agents started by "
                                                 "hand), schedule the scenario's tasks, dispatch, and watch.")
    parser.add_argument("--scenario", required=True, help="the scenario the twin and agents run")
    parser.add_argument("--key", help="signing key file shared with the agents")
    parser.add_argument("--insecure", action="store_true", help="unsigned fleet link (prints a warning)")
    parser.add_argument("--host", default="0.0.0.0", help="address to listen on (default: %(default)s)")
    parser.add_argument("--port", type=int, default=14550, help="GCS UDP port (default: %(default)s)")
    parser.add_argument("--robots", help="comma-separated robot ids to wait for (default: all in the scenario)")
    parser.add_argument("--algorithm", default="mopfoa")
    parser.add_argument("--budget", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--timeout-s", type=float, default=600.0)
    args = parser.parse_args(argv)
    from ground.dispatch import plan_fleet
    from ground.keys import load_key_or_insecure

    key = load_key_or_insecure(args.key, args.insecure, "ground")
    scenario = load_scenario(args.scenario)
    try:
        robot_ids = [int(r) for r in args.robots.split(",")] if args.robots else [r.id for r in scenario.robots]
    except ValueError:
        parser.error(f"--robots: {args.robots!r} is not a comma-separated list of robot ids")
    unknown = sorted(set(robot_ids) - {r.id for r in scenario.robots})
    if unknown:
        parser.error(f"--robots: {scenario.name} has no robot {', '.join(map(str, unknown))}")
    # schedule for the robots that are there only (a twin started with --robots N runs the first N)
    scenario = dataclasses.replace(scenario, robots=tuple(r for r in scenario.robots if r.id in robot_ids))
    plan = plan_fleet(scenario, args.algorithm, args.budget, args.seed)
    for line in plan.describe(scenario):
        print("ground: " + line, flush=True)
    with FleetLink(key, host=args.host, port=args.port) as link:
        print(f"ground: listening on udp {args.host}:{link.port}; waiting for robots {robot_ids}", flush=True)
        link.wait_for_robots(robot_ids, timeout_s=120)
        ok = operate(link, scenario, robot_ids, plan, args.timeout_s)
    print("ground: every mission finished" if ok else "ground: timed out before every mission finished")
    return 0 if ok else 1
