"""Loading a scenario by name, path or generator spec: the shipped files in ``models/scenarios/``.

``load_scenario`` reads the file (UTF-8 YAML), turns read and parse failures into a
``ScenarioError`` naming the file (and line, where YAML gives one), and hands the
document to ``load_document``.
"""

from __future__ import annotations

from pathlib import Path

import yaml

from models.errors import ScenarioError
from models.scenario.reader import load_document
from models.scenario.types import Scenario

SCENARIO_DIR = Path(__file__).resolve().parent.parent / "scenarios"  # models/scenarios/, the shipped YAML files


def shipped_scenarios() -> list[str]:
    return sorted(p.stem for p in SCENARIO_DIR.glob("*.yaml"))


def load_scenario(spec: str | Path) -> Scenario:
    """Load a scenario from a path, a shipped name or ``random:<seed>[:<robots>]``."""
    text = str(spec)
    if text.startswith("random:"):
        from models.scenario_gen import generate

        parts = text.split(":")
        try:
            seed = int(parts[1])
            robots = int(parts[2]) if len(parts) > 2 else 3
            if len(parts) > 3 or seed < 0 or robots < 1:
                raise ValueError
        except (ValueError, IndexError):
            raise ScenarioError(text, "", "expected random:<seed>[:<robots>] with integers seed >= 0, robots >= 1") from None
        return generate(seed, robots)
    path = Path(text)
    if not path.suffix and not path.exists():
        shipped = SCENARIO_DIR / f"{text}.yaml"
        if not shipped.exists():
            raise ScenarioError(
                text, "", f"no such file, and not a shipped scenario ({', '.join(shipped_scenarios())}) or random:<seed>"
            )
        path = shipped
    try:
        raw_text = path.read_text(encoding="utf-8")
    except OSError as error:
        raise ScenarioError(str(path), "", f"cannot read: {error.strerror or error}") from None
    except UnicodeDecodeError as error:
        line = path.read_bytes()[:error.start].count(b"\n") + 1
        raise ScenarioError(str(path), f"line {line}", f"not UTF-8 text (byte 0x{error.object[error.start]:02x} at "
                                                       f"offset {error.start}); save the file as UTF-8") from None
    try:
        document = yaml.safe_load(raw_text)
    except yaml.YAMLError as error:
        mark = getattr(error, "problem_mark", None)
        where = f"line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        raise ScenarioError(str(path), where, f"not valid YAML: {getattr(error, 'problem', error)}") from None
    except (RecursionError, MemoryError):
        # PyYAML's composer recurses once per nesting level; a scenario is a few levels deep
        raise ScenarioError(str(path), "", "not a scenario: the YAML is nested too deeply to read") from None
    if document is None:
        raise ScenarioError(str(path), "", "the file is empty; expected a scenario mapping (name, arena, robots, ...)")
    if not isinstance(document, dict):
        raise ScenarioError(str(path), "", f"expected a scenario mapping (name, arena, robots, ...), "
                                           f"got a YAML {type(document).__name__}")
    return load_document(document, str(path))
