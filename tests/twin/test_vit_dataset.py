"""The detector's dataset: labels agree with hand-placed geometry, the camera sees what the labels say, splits."""

import colorsys
import math

import numpy as np
import pytest

from models.constants import EPUCK
from models.scenario import load_document
from twin.raycast import Footprints
from twin.vit_dataset import (
    CAMERA_OFFSET_M, HUE_BANDS, TEST_HUE_BANDS, label_view, obstacle_circles, random_layout, render_split, split_colour,
)


def _scene(obstacles, people=(), robots=((0.3, 0.5),)):
    document = {
        "name": "hand-placed", "arena": {"width_m": 2.0, "height_m": 1.0}, "obstacles": list(obstacles),
        "chargers": [{"id": "pad", "pose": {"x_m": 0.1, "y_m": 0.1}, "power_w": 2.5}],
        "robots": [{"id": i + 1, "start": {"x_m": x, "y_m": y}, "home_charger": "pad"} for i, (x, y) in enumerate(robots)],
        "people": [{"id": f"p{i}", "radius_m": 0.06, "path": {"kind": "loop", "waypoints_m": [list(xy), [xy[0] + 0.1, xy[1]]]}}
                   for i, xy in enumerate(people)],
    }
    scenario = load_document(document, "test")
    return scenario, Footprints.from_scenario(scenario, extra_circles=obstacle_circles(scenario, camera_robot=1))


def _cylinder(name, x, y, r=0.02, color=(0.9, 0.1, 0.1)):
    return {"id": name, "kind": "cylinder", "x_m": x, "y_m": y, "radius_m": r, "height_m": 0.15, "color": list(color)}


def _at(distance_m, bearing_rad):  # a point seen from the camera of a robot at (0.3, 0.5) facing east
    cx = 0.3 + CAMERA_OFFSET_M
    return cx + distance_m * math.cos(bearing_rad), 0.5 + distance_m * math.sin(bearing_rad)


def test_narrow_cylinder_straight_ahead_is_centre_only_at_its_distance():
    x, y = _at(0.25 + 0.02, 0.0)
    _, fp = _scene([_cylinder("c", x, y)])
    label = label_view(fp, 0.3, 0.5, 0.0)
    assert label.sectors == (False, True, False)
    assert label.nearest_m == pytest.approx(0.25, abs=1e-3) and label.distance_bin == 2  # 20-30 cm


def test_left_and_right_follow_the_bearing_and_far_things_are_not_obstacles():
    xl, yl = _at(0.35, 0.3)  # 0.3 rad to the left (counter-clockwise)
    xr, yr = _at(0.1, -0.35)  # r 1.5 cm at 10 cm: bearings -0.5 to -0.2 rad, all in the right sector
    xf, yf = _at(0.75, 0.0)  # beyond the 0.5 m range
    _, fp = _scene([_cylinder("l", xl, yl), _cylinder("r", xr, yr, r=0.015), _cylinder("far", xf, yf)])
    label = label_view(fp, 0.3, 0.5, 0.0)
    assert label.sectors == (True, False, True)
    assert label.sector_nearest_m[2] == pytest.approx(0.085, abs=2e-3) and label.distance_bin == 0
    # turned around, the robot faces the west wall 0.3 m - 3.25 cm away: everything in range, the wall counts
    back = label_view(fp, 0.3, 0.5, math.pi)
    assert back.sectors == (True, True, True) and back.nearest_m == pytest.approx(0.3 - CAMERA_OFFSET_M, abs=2e-3)


def test_people_and_other_robots_are_obstacles_too():
    xp, yp = _at(0.4 + 0.06, 0.0)  # a 6 cm person at 40 cm subtends 0.15 rad: inside the centre sector
    _, fp = _scene([], people=[(xp, yp)])
    assert label_view(fp, 0.3, 0.5, 0.0).sectors == (False, True, False)
    xr, yr = _at(0.15 + EPUCK.body_radius_m, -0.3)
    _, fp = _scene([], robots=[(0.3, 0.5), (xr, yr)])
    label = label_view(fp, 0.3, 0.5, 0.0)
    assert label.sectors[2] and label.nearest_m == pytest.approx(0.15, abs=3e-3)


def test_the_rendered_camera_sees_what_the_label_says():
    from twin.world import World, WorldConfig

    x, y = _at(0.2 + 0.03, 0.0)
    scenario, fp = _scene([_cylinder("red", x, y, r=0.03, color=(0.9, 0.05, 0.05))])
    assert label_view(fp, 0.3, 0.5, 0.0).sectors == (False, True, False)
    with World(scenario, WorldConfig(camera_hz=5.0, camera_width_px=52, camera_height_px=39, ir_noise=False)) as world:
        rgb = world.camera_rgb(1).astype(int)
    redness = (rgb[:, :, 0] - rgb[:, :, 1:].max(axis=2)).mean(axis=0)  # per column
    assert redness[20:32].mean() > 100 and redness[:10].mean() < 20 and redness[-10:].mean() < 20


def test_test_colours_come_from_hue_bands_never_used_for_training():
    rng = np.random.default_rng(0)
    for split in ("train", "val", "test"):
        for _ in range(200):
            hue = colorsys.rgb_to_hsv(*split_colour(rng, split))[0]
            band = int(hue * HUE_BANDS) % HUE_BANDS
            assert (band in TEST_HUE_BANDS) == (split == "test"), (split, hue)


def test_splits_render_disjoint_layouts_with_consistent_arrays():
    train = render_split("train", 2, 6, progress=False)
    test = render_split("test", 2, 6, progress=False)
    assert train["images"].shape == (12, 39, 52, 3) and train["images"].dtype == np.uint8
    assert train["sectors"].shape == (12, 3) and set(np.unique(train["distance_bin"])) <= set(range(5))
    assert not set(train["layout"]) & set(test["layout"])
    none = train["distance_bin"] == 4
    assert np.array_equal(none, train["sectors"].sum(1) == 0)  # "none within range" iff no sector is blocked
    obstacle_colours = {o.color for o in random_layout(int(test["layout"][0]), "test").obstacles}
    assert all(int(colorsys.rgb_to_hsv(*c)[0] * HUE_BANDS) % HUE_BANDS in TEST_HUE_BANDS for c in obstacle_colours)


def test_the_command_writes_three_splits_and_refuses_bad_counts(tmp_path):
    import os
    import subprocess
    import sys
    from pathlib import Path

    root = Path(__file__).resolve().parents[2]
    env = dict(os.environ, PYTHONPATH=str(root))
    cmd = [sys.executable, "-m", "ground", "vit-dataset", "--out", str(tmp_path), "--train-layouts", "1", "--val-layouts", "1",
           "--test-layouts", "1", "--poses-per-layout", "2", "--no-progress"]
    done = subprocess.run(cmd, cwd=root, env=env, capture_output=True, text=True, timeout=120)
    assert done.returncode == 0, done.stderr
    for split in ("train", "val", "test"):
        with np.load(tmp_path / f"{split}.npz") as data:
            assert data["images"].shape == (2, 39, 52, 3)
    bad = subprocess.run(cmd[:-1] + ["--poses-per-layout", "0"], cwd=root, env=env, capture_output=True, text=True, timeout=120)
    assert bad.returncode != 0 and "--poses-per-layout must be >= 1" in bad.stderr
