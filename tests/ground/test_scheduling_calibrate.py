"""The energy model fitted in the real pybullet twin agrees with the analytic one."""

from __future__ import annotations

import pytest

from ground.scheduling.calibrate import Run, calibrate, fit
from ground.scheduling.energy import EnergyModel
from ground.scheduling.errors import CalibrationError


def test_twin_calibration_recovers_the_power_model():
    pytest.importorskip("pybullet")
    model, runs = calibrate(seconds=2.0)
    analytic = EnergyModel.from_constants()
    assert {r.kind for r in runs} == {"idle", "straight", "turn"}
    assert model.source == "twin"
    for name in ("drive_j_per_m", "turn_j_per_rad", "idle_w", "cruise_speed_mps", "turn_rate_radps"):
        assert getattr(model, name) == pytest.approx(getattr(analytic, name), rel=0.1), name
    assert model.charge_efficiency == pytest.approx(1.0, abs=0.05)
    # the fit explains every run it was made from
    for r in runs:
        predicted = model.drive_j_per_m * r.distance_m + model.turn_j_per_rad * r.turn_rad + model.idle_w * r.time_s
        assert predicted == pytest.approx(r.energy_j, rel=0.05, abs=0.05)


def test_runs_that_cannot_separate_the_terms_are_refused():
    runs = [Run("idle", 1.1, 0.0, 0.0, 1.0), Run("idle", 2.2, 0.0, 0.0, 2.0)]
    with pytest.raises(CalibrationError):
        fit(runs, 1.0)
