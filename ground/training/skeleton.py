"""The plumbing every trainer shares, so that each algorithm's file holds only its algorithm.

A trainer (``dqn.py``, ``federated.py``, ``maddpg.py``, ``vit.py``) reads top to bottom:
config dataclass, envs or data, networks, the training loop. What is the same in all of
them lives here:

* :func:`parse_command`: the config dataclass as a command line (``config_cli``) plus
  ``--log-level`` (``models.logs``), and the command as typed, for the run's records;
* :func:`seed_everything`: torch's CPU threads, torch's seed and the numpy generator
  (each trainer seeds its own envs, which differ in how they take a seed);
* :class:`RunDir`: the run folder ``out_dir/run_name/`` with its ``config.json``, the
  metrics CSV files (:class:`MetricsCSV`), checkpoints and JSON results;
* :class:`Best`: the best evaluation so far, the rule by which ``model.pt`` is kept;
* :func:`progress_bar`: the tqdm bar (``--no-progress`` turns it off);
* :func:`pyplot`, :func:`read_metrics`, :func:`save_figure`: the plotting set-up of
  ``curves.png`` (each trainer draws its own panels).

What a command is asked to print (its one-line result) stays in the trainer's ``main``, on
stdout; diagnostics go through :mod:`logging`.
"""

from __future__ import annotations

import csv
import json
import logging
from dataclasses import asdict
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ground.training.config_cli import parse_config
from models import logs

log = logging.getLogger(__name__)


# ----------------------------------------------------------------------------- the command line


def parse_command(cls: type, argv: list[str], prog: str, description: str,
                  presets: dict[str, dict[str, Any]] | None = None) -> tuple[Any, str]:
    """Parse ``argv`` into an instance of dataclass ``cls`` (``--log-level`` set up, not a field).

    Returns (the config, the command as typed: ``prog`` and ``argv`` joined by spaces).
    """
    config, _preset, options = parse_config(cls, argv, prog, description, presets, add_arguments=logs.add_argument)
    logs.setup(options["log_level"])
    return config, prog + " " + " ".join(argv)


# ----------------------------------------------------------------------------- seeding


def seed_everything(seed: int, threads: int) -> np.random.Generator:
    """Run torch on ``threads`` CPU threads, seed it with ``seed``; returns numpy's generator of ``seed``."""
    import torch

    torch.set_num_threads(threads)
    torch.manual_seed(seed)
    return np.random.default_rng(seed)


# ----------------------------------------------------------------------------- the run folder


class MetricsCSV:
    """One metrics file: its header, then a row per :meth:`write`, flushed so a running training can be read.

    A row is a list in column order or a dict (keys outside the columns are ignored, missing
    ones left empty). Closing twice is safe.
    """

    def __init__(self, path: Path, fields: list[str]) -> None:
        self.path = path
        self.file = path.open("w", newline="")
        self._rows = csv.writer(self.file)
        self._dicts = csv.DictWriter(self.file, fieldnames=fields, extrasaction="ignore")
        self._rows.writerow(fields)

    def write(self, row: list | dict) -> None:
        if isinstance(row, dict):
            self._dicts.writerow(row)
        else:
            self._rows.writerow(row)
        self.file.flush()

    def close(self) -> None:
        self.file.close()

    def __enter__(self) -> "MetricsCSV":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class RunDir:
    """``out_dir/name/``, created with its ``config.json`` (the config's fields, then ``extra``)."""

    def __init__(self, out_dir: str | Path, name: str, config: Any, **extra: Any) -> None:
        self.path = Path(out_dir) / name
        self.path.mkdir(parents=True, exist_ok=True)
        self.write_json("config.json", {**asdict(config), **extra})
        log.info("run folder %s", self.path)

    def csv(self, name: str, fields: list[str]) -> MetricsCSV:
        return MetricsCSV(self.path / name, fields)

    def write_json(self, name: str, data: Any, indent: int = 2, default: Callable | None = None) -> Path:
        path = self.path / name
        path.write_text(json.dumps(data, indent=indent, default=default))
        return path

    def save(self, name: str, checkpoint: dict[str, Any]) -> Path:
        """``torch.save`` a checkpoint dict into the run folder."""
        import torch

        path = self.path / name
        torch.save(checkpoint, path)
        log.debug("saved %s", path)
        return path


class Best:
    """The best score so far and the row it came with; ``offer`` a new one, it wins only if strictly higher.

    ``floor``: the score a first offer must beat (None: the first offer always wins).
    """

    def __init__(self, floor: Any = None) -> None:
        self.score = floor
        self.row: dict[str, Any] | None = None

    def offer(self, score: Any, row: dict[str, Any]) -> bool:
        if self.score is not None and not score > self.score:
            return False
        self.score, self.row = score, row
        return True


# ----------------------------------------------------------------------------- progress and plots


def progress_bar(total: int, unit: str, desc: str, enabled: bool, **options: Any) -> Any:
    """A tqdm bar over ``total`` ``unit``s (disabled when not ``enabled``)."""
    from tqdm import tqdm

    return tqdm(total=total, unit=unit, disable=not enabled, desc=desc, **options)


def pyplot() -> Any:
    """matplotlib's pyplot on the Agg backend (no display needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def read_metrics(path: Path) -> np.ndarray:
    """A metrics CSV as a numpy record array (named columns; one row is still an array)."""
    return np.atleast_1d(np.genfromtxt(path, delimiter=",", names=True))


def save_figure(fig: Any, path: Path, dpi: int = 90) -> Path:
    """Lay out, write and close ``fig``."""
    import matplotlib.pyplot as plt

    fig.tight_layout()
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path
