"""A generic ground control station written with plain pymavlink only (no project code).

Run as a script by ``test_fleet_interop.py``: binds udpin:127.0.0.1:0, prints its port,
then does what generic GCS software does with an ArduPilot vehicle: wait for its heartbeat,
request data streams, upload a mission with the standard handshake (item 0 = home, as
ArduPilot numbers missions), arm, start, download.
"""

import os
import sys
import time

os.environ["MAVLINK20"] = "1"
from pymavlink import mavutil  # noqa: E402

key_hex = open(sys.argv[1]).read().strip()
conn = mavutil.mavlink_connection("udpin:127.0.0.1:0", source_system=255, source_component=190)
conn.setup_signing(bytes.fromhex(key_hex), sign_outgoing=True)
print(conn.port.getsockname()[1], flush=True)
last_beat = 0.0


def beat():
    global last_beat
    if time.time() - last_beat > 0.5:
        last_beat = time.time()
        conn.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def wait(kind, timeout=10.0, condition=lambda m: True):
    deadline = time.time() + timeout
    while time.time() < deadline:
        beat()
        msg = conn.recv_match(type=kind, blocking=True, timeout=0.2)
        if msg is not None and condition(msg):
            return msg
    sys.exit(f"timed out waiting for {kind}")


hb = wait("HEARTBEAT")
target = hb.get_srcSystem()
assert hb.type == mavutil.mavlink.MAV_TYPE_GROUND_ROVER, hb
assert hb.autopilot == mavutil.mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA, hb
assert conn.flightmode == "MANUAL", conn.flightmode  # pymavlink's own Rover mode table
conn.mav.request_data_stream_send(target, 1, mavutil.mavlink.MAV_DATA_STREAM_ALL, 5, 1)
pos = wait("LOCAL_POSITION_NED")
print("position", round(pos.x, 3), round(pos.y, 3), flush=True)

points = [(0.3, 0.5), (0.3, 0.9), (0.35, 1.6), (0.3, 2.0), (0.3, 0.5)]  # NED north, east [m]
conn.mav.mission_count_send(target, 1, len(points) + 1, 0)  # item 0: home
sent = set()
while True:
    msg = wait(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"])
    if msg.get_type() == "MISSION_ACK":
        assert msg.type == mavutil.mavlink.MAV_MISSION_ACCEPTED, msg
        break
    if msg.seq == 0:
        conn.mav.mission_item_int_send(target, 1, 0, mavutil.mavlink.MAV_FRAME_GLOBAL, mavutil.mavlink.MAV_CMD_NAV_WAYPOINT,
                                       0, 1, 0, 0, 0, 0, 0, 0, 0, 0)
    else:
        north, east = points[msg.seq - 1]
        conn.mav.mission_item_int_send(target, 1, msg.seq, mavutil.mavlink.MAV_FRAME_LOCAL_NED,
                                       mavutil.mavlink.MAV_CMD_NAV_WAYPOINT, 0, 1, 2.0, 0, 0, 0,
                                       int(north * 1e4), int(east * 1e4), 0, 0)
    sent.add(msg.seq)
assert sent == set(range(len(points) + 1))
print("mission uploaded", flush=True)

for command, params in [(mavutil.mavlink.MAV_CMD_COMPONENT_ARM_DISARM, [1, 0]), (mavutil.mavlink.MAV_CMD_MISSION_START, [0, 0])]:
    conn.mav.command_long_send(target, 1, command, 0, *(params + [0] * (7 - len(params))))
    ack = wait("COMMAND_ACK", condition=lambda m, command=command: m.command == command)
    assert ack.result == mavutil.mavlink.MAV_RESULT_ACCEPTED, ack
print("armed and started", flush=True)

hb = wait("HEARTBEAT", condition=lambda m: m.base_mode & mavutil.mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
conn.mav.mission_request_list_send(target, 1)
count = wait("MISSION_COUNT").count
assert count == len(points) + 1, count
items = []
for seq in range(count):
    conn.mav.mission_request_int_send(target, 1, seq)
    items.append(wait("MISSION_ITEM_INT", condition=lambda m, seq=seq: m.seq == seq))
conn.mav.mission_ack_send(target, 1, 0)
home = items.pop(0)
assert home.frame == mavutil.mavlink.MAV_FRAME_GLOBAL and abs(home.x) > 0, home  # the robot's home, on the map
assert [(i.x, i.y) for i in items] == [(int(n * 1e4), int(e * 1e4)) for n, e in points]
print("OK", flush=True)
