"""``python -m ground replay info|plot|video|stream FILE.mcap [FILE.mcap ...]``: recorded runs.

Works on the twin's ground truth (``truth.mcap``) and on agents' telemetry logs, one file
or several merged on log time (simulation time in both). A file whose writer crashed (no
summary, no footer) is salvaged: every chunk flushed before the damage is used and the
count of recovered messages is reported (``ground.replay.read``).

- ``info``: like ``mcap info``: duration, start and end, per-topic counts, rates and schemas,
  chunks and compression, metadata, and whether the file is intact.
- ``plot``: one PNG: trajectories over the map, state of charge over time, events and
  detections (``ground.replay.draw``).
- ``video``: the run from above as a GIF (or MP4), optionally with the camera frames.
- ``stream``: re-send the logged MAVLink telemetry to a GCS over UDP (``ground.replay.stream``).
- ``live`` (optional, needs ``pip install foxglove-sdk``): serve the files to Foxglove over
  a websocket bound to 127.0.0.1 (``ground.replay.live``).
"""

from __future__ import annotations

import argparse
import json
import logging
import sys
from pathlib import Path

from ground.replay.read import Recording, ReplayError, read_recordings, salvage_note
from models import cli_args, logs

log = logging.getLogger(__name__)

EPILOG = """examples (the twin writes OUT/truth.mcap; an agent writes --log, default runs/agent-ID-TIME.mcap):
  python -m ground replay info runs/demo/twin/truth.mcap
  python -m ground replay plot runs/demo/twin/truth.mcap runs/agent-*.mcap --out replay.png
  python -m ground replay video runs/demo/twin/truth.mcap runs/agent-1-*.mcap --camera --out run.gif
  python -m ground replay stream runs/agent-*.mcap --to udpout:127.0.0.1:14550 --rate 10x --key fleet.key
  python -m ground replay live runs/demo/twin/truth.mcap runs/agent-*.mcap --wait   (Foxglove: ws://127.0.0.1:8765)

Times are the recordings' log times: simulated seconds since the twin started."""


def _salvage_report(recordings: list[Recording]) -> None:
    for rec in recordings:
        note = salvage_note(rec)
        if note:
            log.warning("%s", note)


def _kib(n: int) -> str:
    return f"{n / 1024:.1f} KiB"


def info_dict(rec: Recording) -> dict:
    """The ``info`` figures of one recording, as plain data (``--json``)."""
    start, end = rec.start_ns, rec.end_ns
    return {
        "file": str(rec.path), "size_bytes": rec.size_bytes, "library": rec.library, "profile": rec.profile,
        "complete": rec.complete, "damage": rec.damage, "good_bytes": rec.good_bytes,
        "messages": len(rec.messages),
        "start_s": start * 1e-9 if start is not None else None, "end_s": end * 1e-9 if end is not None else None,
        "duration_s": (end - start) * 1e-9 if start is not None else 0.0,
        "chunks": rec.chunk_count,
        "compression": {name or "none": {"chunks": c.count, "compressed_bytes": c.compressed_bytes,
                                         "uncompressed_bytes": c.uncompressed_bytes} for name, c in rec.chunks.items()},
        "schemas": sorted({c.schema_name for c in rec.channels.values() if c.schema_name}),
        "channels": [{"id": c.id, "topic": c.topic, "schema": c.schema_name, "schema_encoding": c.schema_encoding,
                      "message_encoding": c.message_encoding, "messages": c.count, "rate_hz": c.rate_hz}
                     for c in sorted(rec.channels.values(), key=lambda c: c.topic)],
        "metadata": rec.metadata, "attachments": rec.attachments,
    }


def print_info(rec: Recording) -> None:
    d = info_dict(rec)
    print(f"file:        {d['file']} ({_kib(d['size_bytes'])})")
    print(f"library:     {d['library']}")
    print(f"profile:     {d['profile'] or '(none)'}")
    if rec.complete and rec.damage is None:
        print("status:      intact (footer read)")
    else:
        print(f"status:      SALVAGED: {d['damage']}; {d['messages']} messages recovered from {d['chunks']} chunks")
    print(f"messages:    {d['messages']}")
    if d["start_s"] is not None:
        print(f"duration:    {d['duration_s']:.3f} s")
        print(f"start:       {d['start_s']:.3f} s")
        print(f"end:         {d['end_s']:.3f} s")
    print(f"chunks:      {d['chunks']}")
    if d["compression"]:
        print("compression:")
        for name, c in d["compression"].items():
            ratio = 100.0 * c["compressed_bytes"] / c["uncompressed_bytes"] if c["uncompressed_bytes"] else 0.0
            print(f"    {name:<6} [{c['chunks']} chunks] [{_kib(c['uncompressed_bytes'])} -> "
                  f"{_kib(c['compressed_bytes'])} ({ratio:.0f} %)]")
    width = max((len(c["topic"]) for c in d["channels"]), default=10)
    print(f"channels:    {len(d['channels'])}")
    for c in d["channels"]:
        rate = f"{c['rate_hz']:8.2f} Hz" if c["rate_hz"] is not None else "       - Hz"
        print(f"    ({c['id']:>3}) {c['topic']:<{width}} {c['messages']:>7} msgs {rate}  : "
              f"{c['schema']} [{c['schema_encoding']}]")
    print(f"schemas:     {len(d['schemas'])}: {', '.join(d['schemas'])}")
    for name, record in d["metadata"].items():
        print(f"metadata:    {name}: " + ", ".join(f"{k}={v}" for k, v in record.items()))
    if d["attachments"]:
        print(f"attachments: {d['attachments']}")


def _info(args) -> int:
    recordings = read_recordings(args.files)
    if args.json:
        text = json.dumps([info_dict(r) for r in recordings], indent=2)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).write_text(text + "\n")
            print(f"info written to {args.json}")
    else:
        for i, rec in enumerate(recordings):
            if i:
                print()
            print_info(rec)
    _salvage_report(recordings)
    return 0


def _title(recordings: list[Recording]) -> str:
    return " + ".join(r.path.name for r in recordings)


def _plot(args) -> int:
    from ground.replay.draw import plot, resolve_scenario
    from ground.replay.tracks import extract

    recordings = read_recordings(args.files)
    _salvage_report(recordings)
    out = plot(extract(recordings), resolve_scenario(recordings, args.scenario), Path(args.out), _title(recordings))
    print(f"plot written to {out}")
    return 0


def _video(args) -> int:
    from ground.replay.draw import resolve_scenario, video
    from ground.replay.tracks import extract

    if args.fps <= 0 or (args.speed is not None and args.speed <= 0):
        raise ReplayError("--fps/--speed", "both must be positive")
    recordings = read_recordings(args.files)
    _salvage_report(recordings)
    out = Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    frames, speed = video(extract(recordings), resolve_scenario(recordings, args.scenario), out, args.fps, args.speed,
                          args.camera, _title(recordings), progress=not args.quiet, size_px=args.size_px)
    print(f"video written to {out}: {frames} frames at {args.fps:g} fps, {speed:.3g}x simulated time")
    return 0


def _stream(args) -> int:
    from ground.replay.stream import load_key, parse_rate, stream_telemetry

    rate = parse_rate(args.rate)
    key = load_key(args.key, allow_open=args.allow_open_key)
    recordings = read_recordings(args.files)
    _salvage_report(recordings)
    result = stream_telemetry(recordings, args.to, rate, key=key, progress=not args.quiet)
    systems = ", ".join(f"system {s}: {n}" for s, n in sorted(result.by_system.items()))
    print(f"sent {result.sent} MAVLink messages ({systems}) {'signed' if result.signed else 'unsigned'} to {args.to}: "
          f"{result.log_span_s:.2f} s of log in {result.wall_s:.2f} s wall")
    return 0


def _live(args) -> int:
    from ground.replay.live import serve

    recordings = read_recordings(args.files)
    _salvage_report(recordings)
    return serve(recordings, port=args.port, rate=args.rate, wait_for_client=args.wait, loop=args.loop,
                 exit_at_end=args.exit_at_end)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m ground replay",
        description="Inspect, plot, animate or re-send recorded runs: the twin's ground-truth MCAP and the agents' "
                    "telemetry MCAPs. Several files are merged on log time (simulated time). Truncated or crashed "
                    "files are salvaged: every chunk flushed before the damage is used, and the count is reported.",
        epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="action", required=True, metavar="ACTION")

    def files(p):  # and --log-level: every action takes both
        p.add_argument("files", nargs="+", metavar="FILE.mcap", help="MCAP recordings (twin truth and/or agent logs)")
        logs.add_argument(p)

    p = sub.add_parser("info", help="duration, topics, counts, rates, schemas, chunks, compression (like `mcap info`)",
                       description="Print what each file holds, like `mcap info`, from a linear read (so it also "
                                   "works on a file without summary): duration, start and end [s of simulated time], "
                                   "per-topic message counts and rates [Hz], schemas, chunk count and compression, "
                                   "metadata, and whether the file is intact or salvaged.")
    files(p)
    p.add_argument("--json", metavar="PATH", help="write the figures as JSON to PATH ('-' for stdout) instead of a table")
    p.set_defaults(run=_info)

    scenario_help = ("scenario for the map: file, shipped name or random:SEED (default: the twin's 'scenario' metadata "
                     "record in the files, else the recorded /scene)")
    p = sub.add_parser("plot", help="PNG: trajectories over the map, state of charge, events and detections",
                       description="Draw one PNG from one or several files merged on time: every robot's trajectory "
                                   "over the map (truth solid, agent-estimated dashed, people faint), detected "
                                   "obstacle points and collisions; state of charge [%%] over simulated time; the "
                                   "twin's events and the agents' detections on a timeline.")
    files(p)
    p.add_argument("--out", default="replay.png", help="PNG to write (default: replay.png)")
    p.add_argument("--scenario", help=scenario_help)
    p.set_defaults(run=_plot)

    p = sub.add_parser("video", help="GIF (or MP4) of the run from above, optionally with the camera frames",
                       description="Animate the run from above from the logged poses and the map. The output's suffix "
                                   "picks the format: .gif (Pillow) or .mp4 (OpenCV's mp4v encoder; refused with a "
                                   "clear error if this OpenCV build has none).")
    files(p)
    p.add_argument("--out", default="replay.gif", help="video to write, .gif or .mp4 (default: replay.gif)")
    p.add_argument("--scenario", help=scenario_help)
    p.add_argument("--fps", type=float, default=10.0, help="frames per second of video (default: 10)")
    p.add_argument("--speed", type=float, default=None,
                   help="simulated seconds per video second (default: fit the run into at most 20 s of video)")
    p.add_argument("--camera", action="store_true", help="show the agents' camera frames (foxglove.CompressedImage) "
                                                          "beside the map")
    p.add_argument("--size-px", type=int, default=480, help="height of the frames in pixels (default: 480)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_video)

    p = sub.add_parser("stream", help="re-send the logged MAVLink telemetry to a GCS over UDP",
                       description="Re-encode every MAVLink message the agents sent (/mavlink/tx/*) with pymavlink and "
                                   "send it over UDP in log-time order, each under its original system and component "
                                   "id, so a GCS (QGroundControl, MAVProxy, the ground station) can watch a past run. "
                                   "Received messages (/mavlink/rx/*) are not re-sent.")
    files(p)
    p.add_argument("--to", type=cli_args.udp_url, default="udpout:127.0.0.1:14550",
                   help="where the GCS listens: udpout:HOST:PORT or udp://HOST:PORT (default: udpout:127.0.0.1:14550)")
    p.add_argument("--rate", default="1x", help="replay speed: 1x (real time), 10x, any number, or max (as fast as "
                                                "possible) (default: 1x)")
    p.add_argument("--key", metavar="FILE", type=cli_args.existing_file,
                   help="sign with this MAVLink 2 key file (python -m ground keygen); default unsigned, with a warning")
    p.add_argument("--allow-open-key", action="store_true",
                   help="accept a key file that group or others may read (refused by default: `chmod 600` it)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(run=_stream)

    p = sub.add_parser("live", help="serve the files to Foxglove over a websocket on 127.0.0.1 (needs foxglove-sdk)",
                       description="Play the files back, merged on time, to a Foxglove websocket server bound to "
                                   "127.0.0.1; open Foxglove and connect to ws://127.0.0.1:PORT. Needs the optional "
                                   "foxglove-sdk package (pip install foxglove-sdk).")
    files(p)
    p.add_argument("--port", type=int, default=8765, help="websocket port on 127.0.0.1 (default: 8765)")
    p.add_argument("--rate", default="1x", help="playback speed: 1x, 10x, a number or max (default: 1x)")
    p.add_argument("--wait", action="store_true", help="start playing when the first client subscribes")
    p.add_argument("--loop", action="store_true", help="play again from the start until Ctrl-C")
    p.add_argument("--exit-at-end", action="store_true",
                   help="stop the server after the last message (default: keep serving until Ctrl-C)")
    p.set_defaults(run=_live)
    return parser


def main(argv: list[str]) -> int:
    args = build_parser().parse_args(argv)
    logs.setup(args.log_level)
    return int(args.run(args) or 0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
