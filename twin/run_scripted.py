"""A headless twin run with the built-in scripted driver, in one process.

Used by ``python -m twin run`` (the first Quickstart command until the fleet demo exists)
and by the benchmarks. Writes ``truth.mcap`` and ``report.json`` into the output folder.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from models.scenario import Scenario
from twin.recorder import TruthRecorder, build_report
from twin.scripted import ScriptedDriver, assign_round_robin
from twin.world import World, WorldConfig


@dataclass(frozen=True)
class ScriptedRunResult:
    report: dict[str, Any]
    out_dir: Path | None


def run_scripted(
    scenario: Scenario,
    config: WorldConfig,
    duration_s: float,
    out_dir: Path | None,
    speed: float = 0.0,
    progress: bool = True,
) -> ScriptedRunResult:
    """Drive every robot with a ``ScriptedDriver`` until all are parked or ``duration_s``."""
    from tqdm import tqdm

    assignment = assign_round_robin(scenario)
    wall_start = time.perf_counter()
    with World(scenario, config) as world:
        drivers = {rid: ScriptedDriver(scenario, rid, assignment[rid]) for rid in world.robots}
        recorder = TruthRecorder(out_dir / "truth.mcap", world) if out_dir else None
        try:
            if recorder:
                recorder.log(2, f"scripted run of {scenario.name} with {len(drivers)} robots")
            bar = tqdm(total=round(duration_s), unit="sim s", disable=not progress or None, leave=False,
                       desc=f"twin {scenario.name}")
            last_whole = 0
            while world.sim_time_s < duration_s and not all(d.done for d in drivers.values()):
                for rid, driver in drivers.items():
                    truth = world.robot_truth(rid)
                    if world.camera_due():
                        world.set_camera_streaming(rid, True)
                        world.camera_rgb(rid)
                    out = driver.command(truth.x_m, truth.y_m, truth.yaw_rad, world.sim_time_s)
                    world.set_wheel_speeds(rid, out.left_radps, out.right_radps)
                    if out.gripper is not None:
                        ok, detail = world.gripper(rid, out.gripper)
                        if recorder:
                            recorder.log(2 if ok else 3, f"robot {rid} gripper: {detail}")
                world.ir_ranges()
                world.step()
                if recorder:
                    recorder.record()
                if speed > 0:
                    ahead = world.sim_time_s / speed - (time.perf_counter() - wall_start)
                    if ahead > 0:
                        time.sleep(ahead)
                whole = int(world.sim_time_s)
                if whole > last_whole:
                    bar.update(whole - last_whole)
                    bar.set_postfix(tasks=f"{len(world.tasks_done)}/{len(scenario.tasks)}")
                    last_whole = whole
            bar.close()
            abandoned = {str(rid): d.abandoned for rid, d in drivers.items() if d.abandoned}
            report = build_report(world, time.perf_counter() - wall_start,
                                  {"driver": "scripted", "legs_abandoned": abandoned})
        finally:
            if recorder:
                recorder.close()
    if out_dir:
        (out_dir / "report.json").write_text(json.dumps(report, indent=2) + "\n")
    return ScriptedRunResult(report, out_dir)


def format_report(report: dict[str, Any]) -> str:
    """A human-readable table of a run report."""
    lines = [
        f"scenario {report['scenario']}  seed {report['seed']}  driver {report.get('driver', '?')}",
        f"tasks {report['tasks_completed']}/{report['tasks_total']} (success {report['success_rate']:.0%})  "
        f"clutter delivered {report['clutter_delivered']}",
        f"sim {report['sim_time_s']:.1f} s  wall {report['wall_time_s']:.1f} s  real-time factor {report['rtf']}",
        f"path {report['path_length_m']:.2f} m  energy {report['energy_j']:.1f} J  charged {report['energy_charged_j']:.1f} J "
        f"in {report['charge_time_s']:.1f} s costing {report['charge_cost']:.5f} {report['currency'] or ''}",
        f"collisions static {report['collisions_static']}  robot {report['collisions_robot']}  "
        f"person {report['collisions_person']}  battery depletions {report['battery_depletions']}",
        "",
        f"{'robot':>5} {'x [m]':>7} {'y [m]':>7} {'SoC':>6} {'path [m]':>9} {'energy [J]':>10} {'charged [J]':>11} {'coll.':>5}",
    ]
    for rid, r in report["robots"].items():
        lines.append(
            f"{rid:>5} {r['x_m']:7.3f} {r['y_m']:7.3f} {r['soc_frac']:6.1%} {r['path_length_m']:9.2f} "
            f"{r['energy_used_j']:10.1f} {r['energy_charged_j']:11.1f} {r['collisions']:5d}"
        )
    return "\n".join(lines)
