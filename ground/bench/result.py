"""What a benchmark suite returns, and the self-describing JSON ``python -m ground bench`` writes.

A suite (``ground.__main__.BENCH_SUITES``) returns either a plain dict of named figures or a
``BenchResult``, which adds how many independent runs stand behind each figure (``samples``:
runs, missions, seeds, instances, episodes or frames, as the suite says in its code) and
short notes on how to read one (``notes``). ``measure`` runs a suite and wraps what it
returns as::

    {"meta": {"suite": "link", "quick": true, "arguments": [...], "commit": "<sha>" | "unknown",
              "dirty": false | true | null, "started_utc": "2026-12-16T19:40:00+00:00",
              "duration_s": 61.2, "machine": {"cpus": 2, "load_1min_at_start": 0.8,
              "python": "3.11.9", "platform": "Linux-..."},
              "samples": {"upload100_p99_ms": 5}, "notes": {"upload100_p99_ms": "max of 5 ..."},
              "settings": {...}},
     "figures": {... exactly what the suite returned ...}}

Figures keep the names and values the suites have always produced: results are read by
those names (``ground.bench.report`` reads old flat files too).
"""

from __future__ import annotations

import os
import platform
import subprocess
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

ROOT = Path(__file__).resolve().parents[2]
MIN_SAMPLES_FOR_PERCENTILE = 100  # fewer than this, a tail percentile is just the largest sample: say so
GIT_TIMEOUT_S = 10.0


@dataclass
class BenchResult:
    """A suite's figures with their sample sizes and reading notes (both keyed by figure name)."""

    figures: dict[str, Any]
    """Named figures (numbers), plus any per-run rows or goals a suite keeps beside them."""
    samples: dict[str, int] = field(default_factory=dict)
    """Figure name -> number of independent runs (missions, seeds, instances...) behind it."""
    notes: dict[str, str] = field(default_factory=dict)
    """Figure name -> how to read it (a max standing in for a percentile, a threshold --quick changed)."""
    settings: dict[str, Any] = field(default_factory=dict)
    """What the suite ran with beyond ``--quick`` (seeds, fleet size...), when it says so."""

    def update(self, other: dict | BenchResult) -> None:
        """Add another part's figures, samples, notes and settings (a suite built in sections)."""
        other = as_result(other)
        self.figures.update(other.figures)
        self.samples.update(other.samples)
        self.notes.update(other.notes)
        self.settings.update(other.settings)


def as_result(returned: dict | BenchResult) -> BenchResult:
    """A suite's return value as a ``BenchResult`` (a plain dict has no samples or notes)."""
    return returned if isinstance(returned, BenchResult) else BenchResult(dict(returned))


def percentile_or_max(values: Sequence[float], q: float) -> tuple[float, str | None]:
    """The ``q`` quantile (nearest rank, ``0 < q <= 1``) of ``values`` and ``None``; or, with fewer
    than ``MIN_SAMPLES_FOR_PERCENTILE`` values, their max and a note saying so.

    Meant for tail figures (p95, p99): under 100 samples a p99 cannot be told from the max, and
    calling it a percentile overstates what was measured. Medians use ``statistics.median``.
    """
    if not 0.0 < q <= 1.0:
        raise ValueError(f"quantile {q!r} is not in (0, 1]")
    if not values:
        raise ValueError("no values to take a percentile of")
    ordered = sorted(values)
    n = len(ordered)
    if n < MIN_SAMPLES_FOR_PERCENTILE:
        return ordered[-1], f"max of {n} sample{'' if n == 1 else 's'} (too few for a percentile)"
    return ordered[min(n - 1, round(q * (n - 1)))], None


def git_state(repo: Path | None = None) -> tuple[str, bool | None]:
    """(``git rev-parse HEAD`` of ``repo`` (default: this checkout), whether ``git status --porcelain``
    lists anything), or ("unknown", None) when git is absent or ``repo`` is not a checkout. Never raises."""
    repo = ROOT if repo is None else repo

    def git(*args: str) -> str:
        # --no-optional-locks: a benchmark must not take the index lock from someone working in the tree
        return subprocess.run(["git", "--no-optional-locks", *args], cwd=repo, capture_output=True, text=True,
                              timeout=GIT_TIMEOUT_S, check=True).stdout

    try:
        commit = git("rev-parse", "HEAD").strip()
        dirty = bool(git("status", "--porcelain").strip())
    except (OSError, subprocess.SubprocessError):
        return "unknown", None
    return (commit, dirty) if commit else ("unknown", None)


def machine() -> dict[str, Any]:
    """CPU count, 1-minute load average (None where the OS has none), Python and platform."""
    try:
        load = round(os.getloadavg()[0], 2)
    except (AttributeError, OSError):
        load = None
    return {"cpus": os.cpu_count(), "load_1min_at_start": load, "python": platform.python_version(),
            "platform": platform.platform()}


def measure(suite: str, run: Callable[..., dict | BenchResult], *, quick: bool, arguments: list[str],
            repo: Path | None = None) -> dict[str, Any]:
    """Run ``run(quick=quick)`` and return ``{"meta": ..., "figures": ...}`` (see the module doc).

    ``arguments`` is the command line given to ``python -m ground bench``; the commit, machine
    and load are taken before the suite starts, the duration [s] is the suite's wall time."""
    commit, dirty = git_state(repo)
    started_utc = datetime.now(UTC).isoformat(timespec="seconds")
    host = machine()
    t0 = time.monotonic()
    result = as_result(run(quick=quick))
    duration_s = time.monotonic() - t0
    meta = {"suite": suite, "quick": bool(quick), "arguments": list(arguments), "commit": commit, "dirty": dirty,
            "started_utc": started_utc, "duration_s": round(duration_s, 3), "machine": host,
            "samples": dict(result.samples), "notes": dict(result.notes), "settings": dict(result.settings)}
    return {"meta": meta, "figures": result.figures}
