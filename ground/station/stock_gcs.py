"""Stock MAVProxy in its own process, driven line by line through its prompt, as a user types.

MAVProxy reads commands from stdin in its interactive loop even when stdin is a pipe
(``input()`` without a terminal); ``--daemon`` and ``--non-interactive`` stop it reading
stdin at all, so neither is used. Closing stdin makes it exit; ``close()`` also kills it.

What it prints is read in a background thread. Its prompt (``MANUAL> ``, ``AUTO> ``: the
vehicle's mode name from MAVProxy's own table) is written, without a newline, each time it
reads a line; the reader takes prompts off the start of lines and keeps them apart, so a
pattern sees the text alone, and ``mode()`` reads the prompt MAVProxy prints after an
empty line (the mode it believes in at that moment).

``run_operations()`` is ``bench link``'s stock-GCS check: MAVProxy operates one agent on
the warehouse twin with the operations of the MAVProxy tests
(``tests/agent/test_stock_gcs_mavproxy.py``, which also judge the robot's motion from the
twin's ground truth), and says which worked.
"""

from __future__ import annotations

import codecs
import contextlib
import math
import os
import re
import secrets
import shutil
import socket
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from ground.errors import GroundError

# MAVProxy always loads `link`; these are the modules the tests use (`rtl` is the mode module's
# "a mode name typed as a command"). Stock MAVProxy's default list adds ftp, fence, rally and more:
# with `ftp` it tries MAVLink FTP for the parameter list first (three opens a second apart, then
# PARAM_REQUEST_LIST), with `fence` it says "fence breach" unless SYS_STATUS reports a healthy geofence.
MODULES = "signing,wp,param,mode,arm"
TAIL_LINES = 60
PROMPT = re.compile(r"([A-Za-z][A-Za-z0-9_()]*)> ")  # at the start of a line: MAV> MANUAL> Mode(3)>


def _glued_prompt() -> re.Pattern:
    """A prompt written between another thread's text and its newline (print() writes them apart):
    one of the mode names MAVProxy can show, at the end of a line."""
    from pymavlink import mavutil

    names = {"MAV"} | set(mavutil.px4_map)
    for table in mavutil.AP_MAV_TYPE_MODE_MAP.values():
        names |= set(table.values())
    alternatives = "|".join(re.escape(n) for n in sorted(names, key=len, reverse=True))
    return re.compile(rf"(Mode\(\d+\)|{alternatives})> $")
STATUS_FIELD = re.compile(r"(\w+) : ([^,}]*)")


class MAVProxyError(GroundError, AssertionError):  # an AssertionError too: pytest reports it as a failed check
    """MAVProxy did not print what was expected in time (or exited); the message ends with its output."""


def mavproxy_script() -> Path | None:
    """``mavproxy.py`` next to this interpreter (a venv's bin/), else on PATH; None when not installed."""
    beside = Path(sys.executable).with_name("mavproxy.py")
    if beside.exists():
        return beside
    found = shutil.which("mavproxy.py")
    return Path(found) if found else None


def free_udp_port() -> int:
    """A port the OS just gave out on 127.0.0.1 (closed again: the caller binds it next)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@dataclass(frozen=True)
class Line:
    index: int
    time_s: float  # time.monotonic() when it arrived
    text: str  # without the prompts before it


class MAVProxy:
    """One MAVProxy process on ``udpin:127.0.0.1:port``. ``close()`` is safe to call twice."""

    def __init__(self, port: int, home: Path, *, modules: str = MODULES, extra_args: tuple[str, ...] = ()) -> None:
        """``home`` becomes MAVProxy's $HOME and working folder, so no user's ~/.mavinit.scr or
        ~/.mavproxy/signing.keys changes what it does."""
        script = mavproxy_script()
        if script is None:
            raise FileNotFoundError("mavproxy.py is neither beside sys.executable nor on PATH (pip install MAVProxy)")
        self.port = port
        home.mkdir(parents=True, exist_ok=True)
        self.argv = [sys.executable, str(script), f"--master=udpin:127.0.0.1:{port}", "--no-state",
                     "--source-system=255", f"--default-modules={modules}", *extra_args]
        env = dict(os.environ, HOME=str(home), PYTHONUNBUFFERED="1")
        env.pop("DISPLAY", None)  # no map, no console, no wx
        self._lock = threading.Lock()
        self._arrived = threading.Condition(self._lock)
        self.lines: list[Line] = []
        self.prompts: list[tuple[int, str]] = []  # (number of lines before it, the mode name it shows)
        self._partial = ""
        self._glued = _glued_prompt()
        self._closed = False
        self.process = subprocess.Popen(self.argv, cwd=home, env=env, stdin=subprocess.PIPE,
                                        stdout=subprocess.PIPE, stderr=subprocess.STDOUT)
        self._reader = threading.Thread(target=self._read, name=f"mavproxy-{port}", daemon=True)
        self._reader.start()

    # -- output ------------------------------------------------------------------------

    def _read(self) -> None:
        fd = self.process.stdout.fileno()
        decoder = codecs.getincrementaldecoder("utf-8")("replace")  # a chunk may end inside a character
        while True:
            try:
                chunk = os.read(fd, 65536)
            except OSError:
                chunk = b""
            with self._arrived:
                if not chunk:
                    if self._partial:
                        self._add_line(self._partial)
                        self._partial = ""
                    self._arrived.notify_all()
                    return
                self._partial += decoder.decode(chunk).replace("\r", "")
                while True:
                    prompt = PROMPT.match(self._partial)
                    if prompt:
                        self.prompts.append((len(self.lines), prompt.group(1)))
                        self._partial = self._partial[prompt.end():]
                    elif "\n" in self._partial:
                        text, self._partial = self._partial.split("\n", 1)
                        self._add_line(text)
                    else:
                        break
                self._arrived.notify_all()

    def _add_line(self, text: str) -> None:
        glued = self._glued.search(text)
        if glued:
            self.prompts.append((len(self.lines), glued.group(1)))
            text = text[:glued.start()]
        self.lines.append(Line(len(self.lines), time.monotonic(), text))

    def mark(self) -> int:
        """The index the next line will have: pass it as ``since`` to look only at what comes after."""
        with self._lock:
            return len(self.lines)

    def tail(self, count: int = TAIL_LINES) -> str:
        with self._lock:
            text = [f"  | {line.text}" for line in self.lines[-count:]]
            if self._partial:
                text.append(f"  | {self._partial}  (no newline yet)")
        return "\n".join(text)

    def _fail(self, what: str) -> MAVProxyError:
        code = self.process.poll()
        state = f"MAVProxy exited with {code}" if code is not None else "MAVProxy still running"
        return MAVProxyError(f"{what} ({state}; last {TAIL_LINES} lines of its output:)\n{self.tail()}")

    def expect(self, pattern: str, timeout_s: float = 10.0, since: int | None = None) -> re.Match:
        """Wait until a line printed at or after index ``since`` (default: everything) matches
        ``pattern`` (``re.search``); the match. ``MAVProxyError`` with its output when none does."""
        regex = re.compile(pattern)
        start = 0 if since is None else since
        deadline = time.monotonic() + timeout_s
        with self._arrived:
            while True:
                for line in self.lines[start:]:
                    found = regex.search(line.text)
                    if found:
                        return found
                start = max(start, len(self.lines))
                left = deadline - time.monotonic()
                if left <= 0 or (self.process.poll() is not None and not self._reader.is_alive()):
                    break
                self._arrived.wait(min(left, 0.2))
        raise self._fail(f"no line matching {pattern!r} within {timeout_s:g} s")

    def matches(self, pattern: str, since: int = 0) -> list[re.Match]:
        """Every match of ``pattern`` in the lines from ``since`` on, as they are now."""
        regex = re.compile(pattern)
        with self._lock:
            found = [regex.search(line.text) for line in self.lines[since:]]
        return [m for m in found if m]

    # -- input -------------------------------------------------------------------------

    def send(self, line: str) -> int:
        """Type ``line`` at the prompt; the mark of what it prints from now on."""
        if self.process.poll() is not None:
            raise self._fail(f"cannot send {line!r}")
        since = self.mark()
        try:
            self.process.stdin.write(line.encode() + b"\n")
            self.process.stdin.flush()
        except (BrokenPipeError, ValueError) as error:  # it exited meanwhile
            raise self._fail(f"cannot send {line!r}: {error}") from error
        return since

    def command(self, line: str, pattern: str, timeout_s: float = 10.0) -> re.Match:
        """Type ``line`` and wait for a line after it matching ``pattern``."""
        return self.expect(pattern, timeout_s, since=self.send(line))

    def mode(self, timeout_s: float = 5.0) -> str:
        """The mode name in the prompt MAVProxy prints after an empty line (MAV before a vehicle is seen)."""
        with self._lock:
            before = len(self.prompts)
        self.send("")
        deadline = time.monotonic() + timeout_s
        with self._arrived:
            while len(self.prompts) <= before:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._arrived.wait(min(left, 0.2))
            if len(self.prompts) > before:
                return self.prompts[-1][1]
        raise self._fail(f"no prompt within {timeout_s:g} s after an empty line")

    def wait_mode(self, name: str, timeout_s: float = 10.0, every_s: float = 0.25) -> None:
        """Wait until MAVProxy shows mode ``name`` (its name for the heartbeat's mode): in a prompt
        after an empty line, or in its ``Mode NAME`` announcement, from now on."""
        since = self.mark()
        deadline = time.monotonic() + timeout_s
        seen: list[str] = []
        while True:
            mode = self.mode()
            if not seen or seen[-1] != mode:
                seen.append(mode)
            if mode == name or self.matches(rf"^Mode {re.escape(name)}$", since):
                return
            if time.monotonic() >= deadline:
                raise self._fail(f"MAVProxy never showed mode {name} within {timeout_s:g} s "
                                 f"(its prompt read {' -> '.join(seen)})")
            time.sleep(every_s)

    def status(self, message_type: str, timeout_s: float = 5.0) -> dict[str, str]:
        """The fields of the last ``message_type`` MAVProxy received (``status TYPE``), as text."""
        found = self.command(f"status {message_type}", rf"^(?:\S+ )?{message_type} \{{(.*)\}}", timeout_s)
        return dict(STATUS_FIELD.findall(found.group(1)))

    # -- lifetime ------------------------------------------------------------------------

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        with contextlib.suppress(OSError, ValueError):
            self.process.stdin.close()  # MAVProxy exits at EOF
        try:
            self.process.wait(timeout=3)
        except subprocess.TimeoutExpired:
            self.process.kill()
            self.process.wait(timeout=10)
        self._reader.join(timeout=5)
        self.process.stdout.close()

    def __enter__(self) -> "MAVProxy":
        return self

    def __exit__(self, *exc) -> None:
        self.close()




# -- bench link: the operations a user does from MAVProxy's prompt -------------------------------------

WAYPOINTS = ((0.35, 0.40), (0.85, 0.30), (0.40, 0.25))  # world x east, y north [m] in the warehouse, south of shelf-a
CRUISE_MPS = 0.06
TWIN_SPEED = 5.0


def _scenario_file(folder: Path) -> Path:
    """The warehouse with robot 1 alone: no people, clutter or tasks."""
    import yaml

    from models.scenario import SCENARIO_DIR, load_scenario

    document = yaml.safe_load((SCENARIO_DIR / "warehouse.yaml").read_text())
    document["robots"] = document["robots"][:1]
    for key in ("people", "clutter", "tasks"):
        document.pop(key, None)
    path = folder / "warehouse-mavproxy.yaml"
    path.write_text(yaml.safe_dump(document, sort_keys=False))
    load_scenario(path)
    return path


def write_waypoint_file(path: Path, scenario, robot_id: int, points) -> None:
    """A QGC WPL 110 file as MAVProxy and QGroundControl write them: item 0 home (the robot's home charger),
    then ``points`` (world metres) as ``NAV_WAYPOINT`` in ``MAV_FRAME_GLOBAL_RELATIVE_ALT`` (3)."""
    home = scenario.charger(scenario.robot(robot_id).home_charger).pose.xy
    rows = [(0, 1, 0, *scenario.origin.to_global(*home), scenario.origin.alt_m)]  # home: frame GLOBAL, alt AMSL
    rows += [(i + 1, 0, 3, *scenario.origin.to_global(x, y), 0.0) for i, (x, y) in enumerate(points)]
    lines = ["QGC WPL 110"] + ["\t".join([str(seq), str(current), str(frame), "16", "0", "0", "0", "0",
                                          f"{lat:.8f}", f"{lon:.8f}", f"{alt:g}", "1"])
                               for seq, current, frame, lat, lon, alt in rows]
    path.write_text("\n".join(lines) + "\n")


def _fetch(mp: MAVProxy, name: str) -> float:
    return float(mp.command(f"param fetch {name}", rf"^{name} = (\S+)", 10).group(1))


def _until(condition, timeout_s: float, what: str, every_s: float = 0.25):
    deadline = time.monotonic() + timeout_s
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() >= deadline:
            raise MAVProxyError(f"timed out after {timeout_s:g} s waiting for {what}")
        time.sleep(every_s)


def _position(mp: MAVProxy) -> tuple[int, float, float]:
    p = mp.status("LOCAL_POSITION_NED")
    return int(p["time_boot_ms"]), float(p["y"]), float(p["x"])  # NED: x north, y east


def run_operations(timeout_s: float = 240.0) -> dict[str, tuple[bool, str]]:
    """MAVProxy (its own process, driven at its prompt) operates robot 1 on the warehouse twin; for each
    operation, whether it worked and why not. Judged from what MAVProxy shows (the tests also judge the
    robot's motion from the twin's ground truth)."""
    from ground.station.procs import FleetProcesses
    from models.scenario import load_scenario
    from models.signing import SigningKey

    results: dict[str, tuple[bool, str]] = {}
    with tempfile.TemporaryDirectory(prefix="stock-gcs-") as tmp:
        folder = Path(tmp)
        scenario_path = _scenario_file(folder)
        scenario = load_scenario(scenario_path)
        passphrase = secrets.token_hex(16)
        key_path = folder / "fleet.key"
        SigningKey.from_passphrase(passphrase).save(key_path)
        port = free_udp_port()
        fleet = FleetProcesses(str(scenario_path), [1], port, key_path, folder / "run", speed=TWIN_SPEED,
                               agent_args={1: ["--state", "none", "--params", "none"]})
        started = time.monotonic()
        with MAVProxy(port, folder / "mavproxy-home") as mp:
            try:
                mp.expect(r"Waiting for heartbeat", 30)
                mp.command(f"signing key {passphrase}", r"Setup signing key", 10)
                fleet.start()

                def connect():
                    mp.expect(r"Detected vehicle 1:1 on link 0", 60)
                    mp.expect(r"online system 1", 10)

                def mode_names():
                    heartbeat = mp.status("HEARTBEAT")
                    assert int(heartbeat["autopilot"]) == 3 and int(heartbeat["type"]) == 10, heartbeat
                    assert mp.mode() == "MANUAL", f"prompt reads {mp.mode()}"

                def param_fetch():
                    count = int(mp.command("param fetch", r"Received (\d+) parameters", 30).group(1))
                    assert count >= 13, f"{count} parameters"
                    mp.command("param show CRUISE_SPEED", r"^CRUISE_SPEED\s+0\.1", 5)

                def param_set():
                    mp.send(f"param set CRUISE_SPEED {CRUISE_MPS}")
                    _until(lambda: abs(_fetch(mp, "CRUISE_SPEED") - CRUISE_MPS) < 1e-6, 10, "CRUISE_SPEED read back")

                def wp_load():
                    path = folder / "mission.waypoints"
                    write_waypoint_file(path, scenario, 1, WAYPOINTS)
                    since = mp.send(f"wp load {path}")
                    ack = mp.expect(r"Got MISSION_ACK: TYPE_MISSION: (\w+)", 15, since).group(1)
                    assert ack == "ACCEPTED", ack

                def wp_list():
                    since = mp.send("wp list")
                    mp.expect(rf"Requesting {len(WAYPOINTS) + 1} waypoints", 10, since)
                    rows = r"^(\d+) (\d+) (-?\d+\.\d+) (-?\d+\.\d+) (-?\d+\.\d+) p1="
                    _until(lambda: len(mp.matches(rows, since)) >= len(WAYPOINTS) + 1, 15, "wp list's rows")
                    for row, (x, y) in zip(mp.matches(rows, since)[1:], WAYPOINTS):  # row 0: home
                        lat, lon = scenario.origin.to_global(x, y)
                        assert abs(float(row.group(3)) - lat) < 3e-7 and abs(float(row.group(4)) - lon) < 3e-7, row.group(0)

                def mode_auto():
                    mp.command("arm throttle", r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 10)
                    mp.command("mode AUTO", r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 10)
                    mp.wait_mode("AUTO", 10)
                    _until(lambda: int(mp.status("MISSION_CURRENT")["seq"]) >= 2, 60, "item 1 reached")

                def mode_hold():
                    mp.command("mode HOLD", r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 10)
                    mp.wait_mode("HOLD", 10)
                    t0 = _until(lambda: (p := _position(mp))[0] and p, 10, "a position")[0]
                    first = _until(lambda: (p := _position(mp))[0] >= t0 + 500 and p, 30, "0.5 s in HOLD", 0.05)
                    last = _until(lambda: (p := _position(mp))[0] >= first[0] + 1500 and p, 30, "2 s in HOLD", 0.05)
                    moved = math.hypot(last[1] - first[1], last[2] - first[2])
                    assert moved < 0.005, f"moved {moved:.4f} m in HOLD"

                def mission_completes():
                    mp.command("mode AUTO", r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 10)
                    _until(lambda: int(mp.status("MISSION_CURRENT").get("mission_state", 0)) == 5, 120,
                           "MISSION_CURRENT state COMPLETE", 0.5)

                def rtl():
                    mp.command("rtl", r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 10)
                    mp.wait_mode("RTL", 10)
                    home = scenario.charger(scenario.robot(1).home_charger).pose.xy
                    # it docks, and charges unless already at the charge target; then it idles there (MANUAL)
                    _until(lambda: math.dist(_position(mp)[1:], home) < 0.03 and mp.mode() in ("DOCK", "MANUAL"), 90,
                           "the robot on its home charger", 0.5)

                def link_loss():
                    found = mp.command("link", r"link 1 (\w+) \((\d+) packets, .*?(\d+) lost, ([\d.]+)% loss", 10)
                    assert found.group(1) == "OK" and float(found.group(4)) < 0.5, found.group(0)

                for name, operation in (("connect", connect), ("mode_names", mode_names), ("param_fetch", param_fetch),
                                        ("param_set", param_set), ("wp_load_global", wp_load), ("wp_list", wp_list),
                                        ("mode_auto", mode_auto), ("mode_hold", mode_hold),
                                        ("mission_completes", mission_completes), ("rtl", rtl), ("link_loss", link_loss)):
                    if time.monotonic() - started > timeout_s:
                        results[name] = (False, "not run: out of time")
                        continue
                    try:
                        operation()
                        results[name] = (True, "")
                    except (MAVProxyError, AssertionError, KeyError, ValueError) as error:
                        results[name] = (False, (str(error).strip().splitlines() or [type(error).__name__])[0][:200])
            finally:
                fleet.stop()
    return results


def waypoints_main(argv: list[str]) -> int:
    """``python -m ground waypoints``: a QGC WPL 110 mission file for a stock GCS from arena points."""
    import argparse

    from models import cli_args, logs
    from models.mission_items import MissionItem, check_item
    from models.mavlink_io import mavlink
    from models.scenario import load_scenario

    parser = argparse.ArgumentParser(
        prog="python -m ground waypoints",
        description="Write a QGC WPL 110 waypoint file (what MAVProxy's `wp load` and QGroundControl read) from "
                    "points in the arena's metres, placed on the map through the scenario's geographic origin: "
                    "item 0 is the robot's home charger, then one NAV_WAYPOINT per point in "
                    "MAV_FRAME_GLOBAL_RELATIVE_ALT. Each point is checked as the agent will check it.")
    parser.add_argument("points", nargs="+", metavar="X,Y", help="world x (east) and y (north) [m] of each waypoint")
    parser.add_argument("--scenario", default="warehouse", help="scenario file or shipped name (default: %(default)s)")
    parser.add_argument("--robot-id", type=cli_args.int_range(1, 250, "robot id"), default=1,
                        help="whose home charger is item 0, and from whose start the points must be reachable "
                             "(default: %(default)s)")
    parser.add_argument("--out", "-o", type=cli_args.output_file, required=True, help="the waypoint file to write")
    logs.add_argument(parser)
    cli_args.old_spelling(parser, "--robot", "--robot-id")
    args = parser.parse_args(argv)
    logs.setup(args.log_level)
    scenario = load_scenario(args.scenario)
    if args.robot_id not in [r.id for r in scenario.robots]:
        parser.error(f"robot {args.robot_id} is not in scenario {scenario.name}")
    points = []
    for i, text in enumerate(args.points):
        try:
            x, y = (float(v) for v in text.split(","))
        except ValueError:
            parser.error(f"point {i + 1} {text!r}: expected X,Y in metres, e.g. 0.4,0.3")
        result, reason = check_item(MissionItem.waypoint(x, y), scenario, args.robot_id)
        if result != mavlink.MAV_MISSION_ACCEPTED:
            parser.error(f"point {i + 1} {text!r}: {reason}")
        points.append((x, y))
    write_waypoint_file(Path(args.out), scenario, args.robot_id, points)
    origin = scenario.origin
    print(f"{args.out}: home + {len(points)} waypoints on the map of {scenario.name} (origin {origin.lat_deg:.6f}, "
          f"{origin.lon_deg:.6f}); in MAVProxy: wp load {args.out}")
    return 0
