"""models.logs: one handler, the chosen level, and stderr as it is when a record comes."""

from __future__ import annotations

import io
import logging
import sys

import pytest

from models import logs


@pytest.fixture(autouse=True)
def _restore_root():
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    levels = {name: logging.getLogger(name).level for name in logs.PACKAGES}
    yield
    root.handlers[:] = handlers
    root.setLevel(level)
    for name, package_level in levels.items():
        logging.getLogger(name).setLevel(package_level)


def test_records_below_the_level_are_dropped_and_a_second_setup_does_not_double_lines(monkeypatch):
    buffer = io.StringIO()
    monkeypatch.setattr(sys, "stderr", buffer)
    logs.setup("info")
    logs.setup("warning")
    log = logging.getLogger("agent.runner")
    log.info("not shown")
    log.warning("bridge silent for %d s", 3)
    assert buffer.getvalue() == "WARNING agent.runner: bridge silent for 3 s\n"


def test_the_handler_writes_to_the_stderr_of_the_moment_not_the_one_at_setup(monkeypatch):
    first, second = io.StringIO(), io.StringIO()
    monkeypatch.setattr(sys, "stderr", first)
    logs.setup("info")
    first.close()  # what pytest's capture does to the stream of a finished test
    monkeypatch.setattr(sys, "stderr", second)
    logging.getLogger("twin").info("serving")
    assert second.getvalue() == "INFO twin: serving\n"


def test_other_libraries_speak_only_from_warnings_up(monkeypatch):
    buffer = io.StringIO()
    monkeypatch.setattr(sys, "stderr", buffer)
    logs.setup("debug")
    logging.getLogger("onnxscript").info("a library's chatter")
    logging.getLogger("onnxscript").warning("a library's warning")
    logging.getLogger("ground.training.export").debug("ours")
    assert buffer.getvalue() == ("WARNING onnxscript: a library's warning\n"
                                 "DEBUG ground.training.export: ours\n")


def test_handlers_others_installed_stay(caplog):
    logs.setup("debug")
    logging.getLogger("ground").debug("kept by caplog too")
    assert "kept by caplog too" in caplog.text


def test_an_unknown_level_is_refused():
    with pytest.raises(ValueError, match="loud"):
        logs.setup("loud")
