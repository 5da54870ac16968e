"""The scripted driver as a separate process on the bridge (``python -m twin drive``).

It is what an agent looks like to the twin, minus the agent's brains: it connects to
its robot's bridge port, answers every tick with wheel speeds from ``ScriptedDriver``
(pose taken from the bridge's ODOMETRY), sends gripper commands, and decodes camera
frames. Used by the benchmarks and the lockstep tests.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from models import cli_args, logs
from models.bridge import BridgeClient
from models.errors import EpuckFleetError
from models.scenario import load_scenario
from twin.scripted import ScriptedDriver, assign_round_robin


def drive(scenario_spec: str, robot_id: int, url: str, max_idle_s: float = 10.0, decode_images: bool = True,
          stop_after_s: float | None = None, silent_after_s: float | None = None) -> dict:
    """Drive until the twin goes quiet for ``max_idle_s``; return counters.

    ``silent_after_s`` (simulated) makes the client stop answering, to test link loss.
    """
    import cv2

    scenario = load_scenario(scenario_spec)
    driver = ScriptedDriver(scenario, robot_id, assign_round_robin(scenario)[robot_id])
    counts = {"frames": 0, "images": 0, "acks": 0}
    with BridgeClient(url, robot_id) as client:
        while True:
            frame = client.recv_frame(max_idle_s)
            if frame is None:
                break
            t = frame.time_usec / 1e6
            if silent_after_s is not None and t >= silent_after_s:
                time.sleep(max_idle_s)
                break
            counts["frames"] += 1
            counts["acks"] += len(frame.acks)
            if frame.jpeg is not None:
                counts["images"] += 1
                if decode_images:
                    cv2.imdecode(np.frombuffer(frame.jpeg, np.uint8), cv2.IMREAD_COLOR)
            out = driver.command(frame.x_m, frame.y_m, frame.yaw_rad, t)
            if out.gripper is not None:
                client.gripper(out.gripper)
            client.send_wheels(frame.time_usec, out.left_radps, out.right_radps)
            if stop_after_s is not None and t >= stop_after_s:
                break
        counts.update(duplicates=client.stats.duplicates, resends=client.stats.resends)
    return counts


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m twin drive",
                                     description="Drive one robot over the bridge with the scripted driver.")
    parser.add_argument("--scenario", required=True, help="the same scenario the twin serves")
    parser.add_argument("--id", type=int, required=True, help="robot id (MAVLink system id)")
    parser.add_argument("--bridge", required=True, help="the twin's port for this robot, e.g. udpout:127.0.0.1:4560")
    parser.add_argument("--wall-max-idle-s", type=float, default=10.0,
                        help="exit after this many wall-clock seconds without a tick (default: %(default)s)")
    parser.add_argument("--sim-stop-after-s", type=float, default=None, help="exit at this simulated time [s]")
    parser.add_argument("--sim-silent-after-s", type=float, default=None,
                        help="stop answering at this simulated time [s] (tests)")
    parser.add_argument("--no-decode", action="store_true", help="do not decode camera JPEGs")
    logs.add_argument(parser)
    cli_args.old_spelling(parser, "--max-idle-s", "--wall-max-idle-s")
    cli_args.old_spelling(parser, "--stop-after-s", "--sim-stop-after-s")
    cli_args.old_spelling(parser, "--silent-after-s", "--sim-silent-after-s")
    args = parser.parse_args(argv)
    logs.setup(args.log_level)
    try:
        counts = drive(args.scenario, args.id, args.bridge, args.wall_max_idle_s, not args.no_decode,
                       args.sim_stop_after_s, args.sim_silent_after_s)
    except EpuckFleetError as error:
        cli_args.print_error(error)
        return 2
    print(" ".join(f"{k}={v}" for k, v in counts.items()), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
