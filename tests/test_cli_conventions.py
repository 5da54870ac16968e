"""Every command line follows the flag conventions written in ``models/cli_args.py``.

The parsers are taken from the commands themselves: ``parse_args`` is replaced for the
duration of one call, so the parser a command builds is caught before it parses anything,
and nothing runs. Checked on every leaf parser (``twin run``, ``ground replay info``...):
each flag has a help text, ``--log-level`` is there, a time in seconds says its clock
(``--sim-...-s`` or ``--wall-...-s``), and ``--robots`` is a count. Old spellings kept by
``cli_args.old_spelling`` still parse, with a one-line warning, and stay out of ``--help``.
"""

from __future__ import annotations

import argparse
import logging
import os
import subprocess
import sys
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest

from models import cli_args

ROOT = Path(__file__).resolve().parents[1]


class _Caught(Exception):
    def __init__(self, parser: argparse.ArgumentParser) -> None:
        super().__init__(parser.prog)
        self.parser = parser


def _parser_of(call: Callable[[], object]) -> argparse.ArgumentParser:
    """The parser ``call`` builds, caught at its ``parse_args`` (a preset pre-parser's ``parse_known_args`` runs)."""

    def catch(self, args=None, namespace=None):  # noqa: ARG001 - parse_args' signature
        raise _Caught(self)

    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(argparse.ArgumentParser, "parse_args", catch)
        try:
            call()
        except _Caught as caught:
            return caught.parser
    raise AssertionError(f"{call} returned without parsing a command line")


def _ground(name: str) -> argparse.ArgumentParser:
    import ground.__main__ as ground_cli

    return _parser_of(lambda: ground_cli._load(ground_cli.SUBCOMMANDS[name][0])([]))


def _twin() -> argparse.ArgumentParser:
    from twin.__main__ import main

    return _parser_of(lambda: main([]))


def _twin_drive() -> argparse.ArgumentParser:
    from twin.scripted_client import main

    return _parser_of(lambda: main([]))


def _agent() -> argparse.ArgumentParser:
    from agent.__main__ import _parser

    return _parser()


def _bench() -> argparse.ArgumentParser:
    import ground.__main__ as ground_cli

    return _parser_of(lambda: ground_cli._bench([]))


def _bench_report() -> argparse.ArgumentParser:
    from ground.bench.report import main

    return _parser_of(lambda: main([]))


def _subcommand_names() -> list[str]:
    import ground.__main__ as ground_cli

    return list(ground_cli.SUBCOMMANDS)


# the training commands get --log-level on another branch: on this one alone their case fails until both are merged
COMMANDS: dict[str, Callable[[], argparse.ArgumentParser]] = {
    "twin": _twin, "twin drive": _twin_drive, "agent": _agent,
    "ground bench": _bench, "ground bench report": _bench_report,
    **{f"ground {name}": (lambda name=name: _ground(name)) for name in _subcommand_names()},
}


def _leaves(parser: argparse.ArgumentParser, name: str) -> Iterator[tuple[str, argparse.ArgumentParser]]:
    """(command, parser) for every parser that parses options itself (subcommands' parsers, recursively)."""
    subs = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
    if not subs:
        yield name, parser
    for action in subs:
        for sub_name, sub in action.choices.items():
            if name == "twin" and sub_name == "drive":
                continue  # a stub: `twin drive` hands its arguments to twin.scripted_client ("twin drive" above)
            yield from _leaves(sub, f"{name} {sub_name}")


def _flags(parser: argparse.ArgumentParser) -> Iterator[tuple[str, argparse.Action]]:
    for action in parser._actions:
        if isinstance(action, argparse._HelpAction) or cli_args.is_old_spelling(action):
            continue
        for flag in action.option_strings:
            if flag.startswith("--"):
                yield flag, action


def _says_its_clock(flag: str) -> bool:
    return flag.startswith(("--sim-", "--wall-"))


def _is_time_in_seconds(flag: str) -> bool:
    return flag.endswith("-s") or any(word in flag for word in ("timeout", "duration", "seconds"))


def test_every_ground_subcommand_and_bench_suite_is_walked():
    import ground.__main__ as ground_cli

    assert {f"ground {name}" for name in ground_cli.SUBCOMMANDS} <= set(COMMANDS)
    (suite,) = [a for a in _bench()._actions if a.dest == "suite"]
    assert set(ground_cli.BENCH_SUITES) <= set(suite.choices)


@pytest.mark.parametrize("command", sorted(COMMANDS))
def test_every_flag_follows_the_conventions(command):
    problems = []
    for name, parser in _leaves(COMMANDS[command](), command):
        flags = dict(_flags(parser))
        if "--log-level" not in flags:
            problems.append(f"{name}: no --log-level")
        for action in parser._actions:
            if isinstance(action, argparse._HelpAction) or cli_args.is_old_spelling(action):
                continue
            if action.help == argparse.SUPPRESS and not action.option_strings:
                continue  # a positional that holds the rest of the line for a subcommand
            if not (action.help or "").strip() or action.help == argparse.SUPPRESS:
                problems.append(f"{name}: {'/'.join(action.option_strings) or action.dest} has no help")
        for flag, action in flags.items():
            if _is_time_in_seconds(flag) and not _says_its_clock(flag):
                problems.append(f"{name}: {flag} is a time that does not say sim or wall (--sim-...-s, --wall-...-s)")
            if flag == "--robots" and action.type not in (int, cli_args.positive_int):
                problems.append(f"{name}: --robots must be a count; a list of ids is --robot-ids")
    assert not problems, "\n".join(problems)


def _ground_run() -> argparse.ArgumentParser:
    return COMMANDS["ground run"]()


@pytest.mark.parametrize("make, argv, dest, value", [
    (_agent, ["--id", "1", "--scenario", "warehouse", "--duration-s", "3"], "wall_duration_s", 3.0),
    (_agent, ["--id", "1", "--scenario", "warehouse", "--reserve", "0.2"], "reserve_frac", 0.2),
    (_agent, ["--id", "1", "--scenario", "warehouse", "--timeout-s", "2"], "wall_tick_timeout_s", 2.0),
    (_twin, ["serve", "--link-timeout-s", "10"], "wall_link_timeout_s", 10.0),
    (_twin, ["run", "--duration-s", "6"], "sim_duration_s", 6.0),
    (_ground_run, ["--scenario", "warehouse", "--robots", "1,2"], "robot_ids", "1,2"),
    (_ground_run, ["--scenario", "warehouse", "--timeout-s", "150"], "wall_timeout_s", 150.0),
])
def test_an_old_spelling_still_parses_with_a_warning(make, argv, dest, value, caplog):
    parser = make()
    with caplog.at_level(logging.WARNING, logger="models.cli_args"):
        args = parser.parse_args(argv)
    assert getattr(args, dest) == value
    old = next(a for a in argv if a.startswith("--") and a not in ("--id", "--scenario"))
    [record] = [r for r in caplog.records if r.name == "models.cli_args"]
    assert record.levelno == logging.WARNING and old in record.getMessage() and "deprecated" in record.getMessage()
    help_text = (parser._subparsers._group_actions[0].choices[argv[0]] if parser._subparsers else parser).format_help()
    assert f"{old} " not in help_text and f"{old}\n" not in help_text  # only the new spelling is shown


def test_the_deprecation_warning_is_one_line_on_stderr():
    result = subprocess.run([sys.executable, "-m", "agent", "--id", "1", "--scenario", "warehouse", "--bridge", "none",
                             "--insecure", "--log", "none", "--params", "none", "--gcs", "udpout:127.0.0.1:9",
                             "--duration-s", "0.2"],
                            cwd=ROOT, env=dict(os.environ, PYTHONPATH=str(ROOT)), capture_output=True, text=True,
                            timeout=60)
    assert result.returncode == 0, result.stderr
    lines = [line for line in result.stderr.splitlines() if "--duration-s" in line]
    assert lines == ["WARNING models.cli_args: --duration-s is deprecated: it is now spelled --wall-duration-s"], \
        result.stderr
    assert "--duration-s" not in result.stdout
