"""``python -m agent``: the on-robot program, one process per robot.

This build has the agent's bridge end only: ``--probe`` connects to the robot's twin
(or real-robot driver) port, answers every tick with zero wheel speeds so lockstep
advances, and prints what the robot senses. The mission executor (fleet link, planner,
avoidance, battery manager, MCAP log) is not built yet; without ``--probe`` the command
says so and exits non-zero rather than pretending to fly a mission.
"""

from __future__ import annotations

import argparse
import math
import sys


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m agent",
        description="The e-puck agent: drives one robot through its bridge (the twin or a real robot's "
                    "driver) and talks to the ground station over MAVLink 2. Never imports torch, the twin or the ground.",
    )
    parser.add_argument("--id", type=int, required=True, help="robot id = MAVLink system id (1..250), as in the scenario")
    parser.add_argument("--scenario", required=True, help="scenario file or shipped name, the same the twin and ground load")
    parser.add_argument("--bridge", default="udpout:127.0.0.1:4560",
                        help="the twin's port for this robot: udpout:HOST:PORT (base port + the robot's index in the "
                             "scenario; default: %(default)s)")
    parser.add_argument("--probe", action="store_true",
                        help="connect to the bridge, answer ticks with zero wheel speeds and print the sensors")
    parser.add_argument("--ticks", type=int, default=20, help="with --probe: how many ticks to print (default: %(default)s)")
    parser.add_argument("--timeout-s", type=float, default=5.0,
                        help="wall-clock wait for the first tick before giving up (default: %(default)s)")
    args = parser.parse_args(argv)

    from models.bridge import BridgeClient
    from models.errors import EpuckFleetError
    from models.scenario import load_scenario

    try:
        scenario = load_scenario(args.scenario)
        if args.id not in [r.id for r in scenario.robots]:
            print(f"error: robot {args.id} is not in scenario {scenario.name} "
                  f"(robots: {', '.join(str(r.id) for r in scenario.robots)})", file=sys.stderr)
            return 2
        if not args.probe:
            print("error: the mission executor is not built yet; use --probe to check the bridge", file=sys.stderr)
            return 2
        with BridgeClient(args.bridge, args.id) as client:
            for tick in range(args.ticks):
                frame = client.recv_frame(args.timeout_s)
                if frame is None:
                    print(f"error: no tick from {args.bridge} in {args.timeout_s:g} s; is the twin serving "
                          f"{scenario.name} and is this robot {args.id}'s port right?", file=sys.stderr)
                    return 1
                ir = " ".join("  -- " if math.isinf(d) else f"{d * 100:4.1f}" for d in frame.ir_m)
                print(f"t={frame.time_usec / 1e6:8.2f} s  x={frame.x_m:6.3f} y={frame.y_m:6.3f} "
                      f"yaw={math.degrees(frame.yaw_rad):7.1f} deg  IR[cm] {ir}  battery {frame.battery.remaining_frac:4.0%} "
                      f"{frame.battery.voltage_v:.2f} V  state {frame.battery.charge_state}"
                      f"{'  camera ' + str(len(frame.jpeg)) + ' B' if frame.jpeg else ''}", flush=True)
                client.send_wheels(frame.time_usec, 0.0, 0.0)
    except EpuckFleetError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
