"""Small scenarios built in code for the twin's tests."""

from __future__ import annotations

import copy

import pytest

from models.scenario import load_document

BASE = {
    "name": "test-arena",
    "arena": {"width_m": 1.5, "height_m": 1.0},
    "grid": {"cell_m": 0.05},
    "obstacles": [],
    "chargers": [{"id": "pad", "pose": {"x_m": 1.3, "y_m": 0.8}, "power_w": 2.5}],
    "robots": [{"id": 1, "start": {"x_m": 0.3, "y_m": 0.5, "yaw_deg": 0}, "home_charger": "pad", "soc_frac": 0.5}],
}


def make_scenario(**changes):
    """A copy of ``BASE`` with top-level keys replaced."""
    document = copy.deepcopy(BASE)
    document.update(copy.deepcopy(changes))
    return load_document(document, "test")


@pytest.fixture
def scenario_factory():
    return make_scenario
