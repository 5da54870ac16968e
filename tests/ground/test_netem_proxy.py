"""The fault-injecting UDP proxy: each impairment does what it says, reproducibly."""

from __future__ import annotations

import socket
import time

from ground.station.netem import Impairment, NetemProxy


def _pipe(impairment: Impairment, count: int = 400, seed: int = 3) -> tuple[list[bytes], NetemProxy]:
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 4 * 1024 * 1024)  # we read only after sending all
    server.bind(("127.0.0.1", 0))
    server.settimeout(0.3)
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    received = []
    with NetemProxy(server.getsockname(), impairment, seed=seed) as proxy:
        for i in range(count):
            client.sendto(f"packet-{i:04d}".encode(), ("127.0.0.1", proxy.port))
            if i % 50 == 0:
                time.sleep(0.005)
        try:
            while True:
                received.append(server.recvfrom(100)[0])
        except socket.timeout:
            pass
    server.close()
    client.close()
    return received, proxy


def test_clean_proxy_forwards_everything_in_order():
    received, proxy = _pipe(Impairment())
    assert received == [f"packet-{i:04d}".encode() for i in range(400)]
    assert proxy.counters.upstream.forwarded == 400


def test_drop_rate_is_close_to_the_setting_and_seeded():
    received, proxy = _pipe(Impairment(drop=0.25))
    assert 0.18 < 1 - len(received) / 400 < 0.32
    assert proxy.counters.upstream.dropped == 400 - len(received)
    again, _ = _pipe(Impairment(drop=0.25))
    assert again == received  # same seed, same losses


def test_duplicates_reordering_and_corruption():
    received, proxy = _pipe(Impairment(duplicate=0.2, reorder=0.2, corrupt=0.1, reorder_ms=5))
    counters = proxy.counters.upstream
    assert len(received) == 400 + counters.duplicated and counters.duplicated > 40
    clean = [p for p in received if p.startswith(b"packet-")]
    assert clean != sorted(clean)  # some overtook others
    assert counters.corrupted > 10
    assert sum(1 for p in received if not p.startswith(b"packet-") or not p[7:].isdigit()) > 0


def test_partition_and_bursts():
    received, proxy = _pipe(Impairment(partition=True), count=50)
    assert received == [] and proxy.counters.upstream.partitioned == 50
    received, proxy = _pipe(Impairment(burst_enter=0.05, burst_exit=0.3))
    lost = 400 - len(received)
    assert proxy.counters.upstream.burst_dropped == lost > 10


def test_answers_come_back_through_the_proxy():
    server = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    server.bind(("127.0.0.1", 0))
    client = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    client.settimeout(2)
    with NetemProxy(server.getsockname(), Impairment(delay_ms=20, jitter_ms=5)) as proxy:
        start = time.monotonic()
        client.sendto(b"ping", ("127.0.0.1", proxy.port))
        data, peer = server.recvfrom(100)
        server.sendto(b"pong", peer)
        assert client.recvfrom(100)[0] == b"pong"
        assert time.monotonic() - start >= 0.03  # delayed both ways
        assert proxy.counters.downstream.forwarded == 1
    server.close()
    client.close()


def test_command_line_help():
    import subprocess
    import sys

    result = subprocess.run([sys.executable, "-m", "ground", "netem", "--help"], capture_output=True, text=True, timeout=60)
    assert result.returncode == 0 and "--drop" in result.stdout and "--reorder" in result.stdout
