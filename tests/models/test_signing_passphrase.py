"""Keys a stock GCS shares (SHA-256 of a passphrase), `ground keygen --passphrase`, and SETUP_SIGNING.

Interop is checked against plain pymavlink, set up the way ``mavutil.setup_signing`` sets
up a GCS's link; the CLI runs as a real process, fed by a pipe and by a pseudo-terminal.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pty
import select
import subprocess
import sys
import time
from pathlib import Path

import pytest
from pymavlink.dialects.v20 import common as plain

from agent.signing_setup import handle_setup_signing
from models.fleet import GCS_COMPONENT_ID, GCS_SYSTEM_ID
from models.mavlink_io import MavCodec, mavlink
from models.signing import SigningError, SigningKey, now_units

ROOT = Path(__file__).resolve().parents[2]
ENV = dict(os.environ, PYTHONPATH=str(ROOT))
PASSPHRASE = "correct-horse-battery-staple"


def _beat():
    return mavlink.MAVLink_heartbeat_message(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)


def _stamp(packet: bytes) -> int:
    return int.from_bytes(packet[-12:-6], "little")


def _stock_gcs(secret: bytes) -> plain.MAVLink:
    """A plain pymavlink MAVLink set up as ``mavutil.mavfile.setup_signing`` does it."""
    mav = plain.MAVLink(None, srcSystem=255, srcComponent=190)
    mav.robust_parsing = True
    mav.signing.secret_key = secret
    mav.signing.sign_outgoing = True
    mav.signing.allow_unsigned_callback = None
    mav.signing.link_id = 1
    mav.signing.timestamp = int((time.time() - 1420070400) * 100 * 1000)
    return mav


def _accepted_by(mav: plain.MAVLink, packet: bytes) -> list:
    return [m for m in (mav.parse_buffer(packet) or []) if m.get_type() != "BAD_DATA"]


# -- the key ------------------------------------------------------------------------------


def test_the_passphrase_key_is_sha256_of_its_utf8_bytes():
    assert SigningKey.from_passphrase(PASSPHRASE).secret == hashlib.sha256(PASSPHRASE.encode()).digest()
    accented = "clé-de-flotte"
    assert SigningKey.from_passphrase(accented).secret == hashlib.sha256(accented.encode("utf-8")).digest()
    assert SigningKey.from_passphrase(PASSPHRASE).secret != SigningKey.from_passphrase(PASSPHRASE + "!").secret


def test_empty_and_short_passphrases_are_refused_unless_short_is_allowed():
    with pytest.raises(SigningError, match="empty"):
        SigningKey.from_passphrase("")
    with pytest.raises(SigningError, match="empty"):
        SigningKey.from_passphrase("", allow_short=True)
    with pytest.raises(SigningError) as info:
        SigningKey.from_passphrase("abc1234")
    assert "7 characters" in str(info.value) and "8" in str(info.value) and "abc1234" not in str(info.value)
    assert SigningKey.from_passphrase("abc1234", allow_short=True).secret == hashlib.sha256(b"abc1234").digest()


def test_a_stock_pymavlink_gcs_with_the_same_passphrase_shares_the_link(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    agent = MavCodec(1, 1, SigningKey.from_passphrase(PASSPHRASE), link_id=1)
    gcs = _stock_gcs(hashlib.sha256(PASSPHRASE.encode()).digest())
    stranger = _stock_gcs(hashlib.sha256(b"another-passphrase").digest())

    from_agent = agent.pack(_beat())
    assert [m.get_type() for m in _accepted_by(gcs, from_agent)] == ["HEARTBEAT"]
    assert _accepted_by(stranger, from_agent) == []

    beat = plain.MAVLink_heartbeat_message(plain.MAV_TYPE_GCS, plain.MAV_AUTOPILOT_INVALID, 0, 0, 0, 3)
    from_gcs = beat.pack(gcs)
    assert [m.get_srcSystem() for m in agent.parse(from_gcs)] == [255]
    from_stranger = beat.pack(stranger)
    assert agent.parse(from_stranger) == [] and agent.signing_stats.bad_signature == 1
    assert list(tmp_path.iterdir()) == []  # a passphrase key names no file to keep timestamps beside


# -- ground keygen --passphrase -------------------------------------------------------------


def _keygen(*args: str, stdin: str = "") -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "ground", "keygen", *args], cwd=ROOT, env=ENV, input=stdin,
                          capture_output=True, text=True, timeout=60)


def test_keygen_reads_a_piped_passphrase_and_writes_the_stock_gcs_key(tmp_path):
    path = tmp_path / "fleet.key"
    done = _keygen(str(path), "--passphrase", stdin=PASSPHRASE + "\n")
    assert done.returncode == 0, done.stderr
    key = SigningKey.load(path)
    assert key.secret == hashlib.sha256(PASSPHRASE.encode()).digest()
    assert path.stat().st_mode & 0o777 == 0o600
    assert key.fingerprint() in done.stdout and "signing key PASSPHRASE" in done.stdout
    assert PASSPHRASE not in done.stdout + done.stderr and key.secret.hex() not in done.stdout + done.stderr

    spaced = tmp_path / "spaced.key"
    assert _keygen(str(spaced), "--passphrase", stdin="  two words  \n").returncode == 0
    assert SigningKey.load(spaced).secret == hashlib.sha256(b"  two words  ").digest()  # only the newline goes


def test_keygen_refuses_to_overwrite_without_force(tmp_path):
    path = tmp_path / "fleet.key"
    assert _keygen(str(path), "--passphrase", stdin=PASSPHRASE + "\n").returncode == 0
    before = path.read_bytes()
    again = _keygen(str(path), "--passphrase", stdin="a-different-passphrase\n")
    assert again.returncode != 0 and "already exists" in again.stderr and "--force" in again.stderr
    assert path.read_bytes() == before
    forced = _keygen(str(path), "--force", "--passphrase", stdin="a-different-passphrase\n")
    assert forced.returncode == 0, forced.stderr
    assert SigningKey.load(path).secret == hashlib.sha256(b"a-different-passphrase").digest()


@pytest.mark.parametrize("stdin, reason", [("\n", "empty"), ("abc\n", "fewer than 8"), ("", "nothing on stdin")])
def test_keygen_refuses_an_empty_or_short_passphrase(tmp_path, stdin, reason):
    path = tmp_path / "fleet.key"
    done = _keygen(str(path), "--passphrase", stdin=stdin)
    assert done.returncode == 2 and not path.exists()
    assert done.stderr.startswith("error: ") and reason in done.stderr and "Traceback" not in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1


def test_a_passphrase_on_the_command_line_works_with_a_history_warning(tmp_path):
    path = tmp_path / "fleet.key"
    done = _keygen(str(path), "--passphrase", PASSPHRASE)
    assert done.returncode == 0, done.stderr
    assert "shell history" in done.stderr
    assert SigningKey.load(path).secret == hashlib.sha256(PASSPHRASE.encode()).digest()
    random_key = tmp_path / "random.key"
    plain_run = _keygen(str(random_key))
    assert plain_run.returncode == 0 and "warning" not in plain_run.stderr.lower()
    assert "PASSPHRASE" not in plain_run.stdout
    assert SigningKey.load(random_key).secret != SigningKey.load(path).secret


def _keygen_on_a_terminal(path: Path, answers: list[bytes]) -> tuple[int, bytes]:
    """Run keygen on a pseudo-terminal, typing ``answers`` at its prompts; (exit code, what it showed)."""
    pid, fd = pty.fork()
    if pid == 0:  # the child: keygen with the terminal as stdin
        try:
            os.chdir(ROOT)
            os.execve(sys.executable, [sys.executable, "-m", "ground", "keygen", str(path), "--passphrase"], ENV)
        finally:
            os._exit(127)
    shown = b""
    deadline = time.monotonic() + 60
    for typed, answer in enumerate(answers):
        while shown.count(b"passphrase") <= typed and time.monotonic() < deadline:  # wait for its prompt
            if select.select([fd], [], [], 0.2)[0]:
                shown += os.read(fd, 1024)
        os.write(fd, answer)
    with contextlib.suppress(OSError):  # the terminal closes when keygen exits
        while time.monotonic() < deadline:
            if select.select([fd], [], [], 0.2)[0]:
                chunk = os.read(fd, 1024)
                if not chunk:
                    break
                shown += chunk
    _, status = os.waitpid(pid, 0)
    os.close(fd)
    return os.waitstatus_to_exitcode(status), shown


def test_keygen_on_a_terminal_asks_twice_without_echo(tmp_path):
    path = tmp_path / "fleet.key"
    code, shown = _keygen_on_a_terminal(path, [PASSPHRASE.encode() + b"\n"] * 2)
    assert code == 0, shown
    assert PASSPHRASE.encode() not in shown  # not echoed
    assert SigningKey.load(path).secret == hashlib.sha256(PASSPHRASE.encode()).digest()

    other = tmp_path / "other.key"
    code, shown = _keygen_on_a_terminal(other, [PASSPHRASE.encode() + b"\n", b"a-typo-in-the-second\n"])
    assert code == 2 and b"differ" in shown and not other.exists()


# -- SETUP_SIGNING ---------------------------------------------------------------------------


@pytest.fixture
def old_key(tmp_path) -> SigningKey:
    path = tmp_path / "keys" / "fleet.key"
    SigningKey.generate().save(path)
    return SigningKey.load(path)


def _setup_signing(secret: bytes, initial_timestamp: int = 0, target: int = 1):
    return mavlink.MAVLink_setup_signing_message(target, 1, list(secret), initial_timestamp)


def _received(codec: MavCodec, sender: MavCodec, message):
    """``message`` as ``codec`` delivers it after ``sender`` packed it (the real receive path)."""
    delivered = codec.parse(sender.pack(message))
    assert len(delivered) == 1
    return delivered[0]


def _signs_with(codec: MavCodec, key: SigningKey) -> bool:
    return len(MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, SigningKey(key.secret)).parse(codec.pack(_beat()))) == 1


@contextlib.contextmanager
def _without_root():
    """Root ignores a folder's mode bits, so drop to ``nobody`` meanwhile; a plain user is refused by the mode alone."""
    if os.geteuid() != 0:
        yield
        return
    os.seteuid(65534)
    try:
        yield
    finally:
        os.seteuid(0)


def test_setup_signing_over_a_signed_link_switches_and_keeps_the_new_key(old_key):
    path = Path(old_key.source)
    agent = MavCodec(1, 1, old_key, link_id=1)
    new = SigningKey.from_passphrase("the-new-fleet-passphrase")
    ahead = now_units() + 3600 * 100_000  # the GCS's clock an hour ahead of ours
    message = _received(agent, MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, old_key, link_id=9),
                        _setup_signing(new.secret, ahead))

    accepted, text = handle_setup_signing(agent, path, message)
    assert accepted, text
    assert new.fingerprint() in text and path.name in text and len(text) <= 150 and new.secret.hex() not in text
    assert _signs_with(agent, new) and not _signs_with(agent, old_key)
    assert _stamp(agent.pack(_beat())) > ahead

    new_gcs = MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, SigningKey(new.secret), link_id=10)
    new_gcs._mav.signing.timestamp = ahead + 1000
    assert len(agent.parse(new_gcs.pack(_beat()))) == 1
    assert agent.parse(MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, old_key, link_id=9).pack(_beat())) == []

    assert SigningKey.load(path).secret == new.secret and path.stat().st_mode & 0o777 == 0o600
    assert sorted(p.name for p in path.parent.iterdir() if p.name.endswith(".tmp")) == []
    agent.close()
    restarted = MavCodec(1, 1, SigningKey.load(path), link_id=1)
    assert _stamp(restarted.pack(_beat())) > ahead  # the raised timestamp was kept beside the key


def test_rekey_keeps_timestamps_increasing_and_moves_them_beside_the_new_key(old_key, tmp_path):
    codec = MavCodec(1, 1, old_key, link_id=1)
    codec._mav.signing.timestamp = now_units() + 10_000_000  # we signed far ahead of the clock
    last_old = [_stamp(codec.pack(_beat())) for _ in range(3)][-1]  # only the first reached the file
    new = SigningKey(SigningKey.from_passphrase(PASSPHRASE).secret, str(tmp_path / "other" / "new.key"))
    (tmp_path / "other").mkdir()
    codec.rekey(new)  # no initial_timestamp: ours is ahead anyway
    stamps = [_stamp(codec.pack(_beat())) for _ in range(3)]
    assert last_old < stamps[0] < stamps[1] < stamps[2]
    codec.close()
    assert _stamp(MavCodec(1, 1, new).pack(_beat())) > stamps[-1]  # persisted beside the new key
    assert _stamp(MavCodec(1, 1, old_key).pack(_beat())) > last_old  # and the old key's file got its last one
    with pytest.raises(SigningError, match="unsigned"):
        MavCodec(1, 1).rekey(new)


def test_setup_signing_is_refused_on_an_unsigned_agent(old_key):
    path = Path(old_key.source)
    before = path.read_bytes()
    agent = MavCodec(1, 1)
    message = _received(agent, MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID),
                        _setup_signing(SigningKey.from_passphrase("an-attacker-passphrase").secret))
    accepted, text = handle_setup_signing(agent, path, message)
    assert not accepted and "unsigned" in text and "--key" in text
    assert path.read_bytes() == before
    assert agent.pack(_beat())[2] & mavlink.MAVLINK_IFLAG_SIGNED == 0  # still unsigned: nothing switched on


def test_an_all_zero_key_cannot_switch_signing_off(old_key):
    path = Path(old_key.source)
    before = path.read_bytes()
    agent = MavCodec(1, 1, old_key, link_id=1)
    message = _received(agent, MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, old_key), _setup_signing(bytes(32)))
    accepted, text = handle_setup_signing(agent, path, message)
    assert not accepted and "disable signing" in text and "remotely" in text
    assert path.read_bytes() == before and _signs_with(agent, old_key)


def test_a_key_file_that_cannot_be_written_refuses_the_change(old_key):
    path = Path(old_key.source)
    before = path.read_bytes()
    agent = MavCodec(1, 1, old_key, link_id=1)
    new = SigningKey.from_passphrase("the-new-fleet-passphrase")
    message = _received(agent, MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, old_key), _setup_signing(new.secret))
    path.parent.chmod(0o500)
    try:
        with _without_root():
            accepted, text = handle_setup_signing(agent, path, message)
    finally:
        path.parent.chmod(0o700)
    assert not accepted and "old key kept" in text and "cannot write" in text and path.name in text
    assert path.read_bytes() == before
    assert _signs_with(agent, old_key) and not _signs_with(agent, new)
    assert len(agent.parse(MavCodec(GCS_SYSTEM_ID, GCS_COMPONENT_ID, old_key, link_id=4).pack(_beat()))) == 1
