"""The obstacle detector's dataset: random scenes rendered by the twin's camera, labelled by geometry.

    python -m ground vit-dataset --out runs/vit_dataset            # train / val / test .npz

Each layout is a scenario document (``models.scenario.load_document``): a random arena
with 3-8 boxes and cylinders of random sizes, heights and colours, 0-2 people
(cylinders, the twin's people), 0-4 clutter cubes and 1-3 e-pucks. The twin's ``World``
builds it in pybullet; the first robot is placed at many free poses (half of them
facing an obstacle from 4-60 cm, the rest anywhere) and ``World.camera_rgb`` renders its
forward camera (TinyRenderer, 52 x 39 px, 0.84 rad horizontal field of view: the real
e-puck's). Labels come from ground-truth geometry by exact ray casting in the floor plane
from the camera (``twin/raycast.py``) against obstacles, walls, people and other robots:

* ``sectors`` [3] (left, centre, right): an obstacle within ``DETECTION_RANGE_M`` of the
  camera along some ray of the sector; the field of view is cut into three equal sectors
  of 0.28 rad (left = positive bearing, counter-clockwise);
* ``nearest_m``: the nearest hit over the whole field of view (``inf`` if none within
  range), and its bin ``distance_bin`` over ``DISTANCE_BIN_EDGES_M`` (the last bin = none
  within range).

Interpretation (ours): the paper's sect. 4.3 says the ViT's head predicts "a probability
distribution across different types of obstacles or a segmentation map"; we predict what
a local avoidance step needs (is each sector blocked, how near is the nearest thing).
Clutter cubes are drawn but are not obstacles: in the twin they are visual only (no
collision body) and are what the robot picks up, so they act as distractors.

Splits: ``train`` and ``val`` use colours from nine of twelve hue bands; ``test`` uses
only the other three bands, and every split's layouts come from its own seed stream, so
test layouts and colours are never seen in training (``val`` has unseen layouts in
training colours).
"""

from __future__ import annotations

import argparse
import colorsys
import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from models import logs
from models.constants import EPUCK
from models.errors import ScenarioError
from models.scenario import Scenario, load_document

# the label definitions live with the runtime that reads the detector's outputs
from models.onnx_detector import DETECTION_RANGE_M, DISTANCE_BIN_EDGES_M, DISTANCE_BIN_NAMES  # noqa: E402

HALF_FOV_RAD = EPUCK.camera_fov_rad / 2.0
SECTOR_EDGES_RAD = (HALF_FOV_RAD, HALF_FOV_RAD / 3.0, -HALF_FOV_RAD / 3.0, -HALF_FOV_RAD)  # left..right
RAYS_PER_SECTOR = 24
HUE_BANDS = 12
TEST_HUE_BANDS = (1, 5, 9)
SPLIT_SEED_OFFSET = {"train": 0, "val": 1_000_000, "test": 2_000_000}
CAMERA_OFFSET_M = EPUCK.body_radius_m - 0.003  # the twin's camera sits this far ahead of the centre


@dataclass(frozen=True)
class ViewLabel:
    sectors: tuple[bool, bool, bool]  # left, centre, right
    sector_nearest_m: tuple[float, float, float]
    nearest_m: float
    distance_bin: int


def camera_origin(x_m: float, y_m: float, yaw_rad: float) -> tuple[float, float]:
    return x_m + CAMERA_OFFSET_M * math.cos(yaw_rad), y_m + CAMERA_OFFSET_M * math.sin(yaw_rad)


def distance_bin(nearest_m: float) -> int:
    return int(np.searchsorted(DISTANCE_BIN_EDGES_M, nearest_m, side="right")) if math.isfinite(nearest_m) else len(DISTANCE_BIN_EDGES_M)


def obstacle_circles(scenario: Scenario, camera_robot: int | None) -> list[tuple[float, float, float]]:
    """People (at their start) and the robots other than ``camera_robot`` as circles (x, y, r)."""
    circles = [(p.start[0], p.start[1], p.radius_m) for p in scenario.people]
    circles += [(r.start.x_m, r.start.y_m, EPUCK.body_radius_m) for r in scenario.robots if r.id != camera_robot]
    return circles


def label_view(footprints, x_m: float, y_m: float, yaw_rad: float, range_m: float = DETECTION_RANGE_M) -> ViewLabel:
    """Ground truth of what the camera of a robot at (x, y, yaw) faces (see the module doc).

    ``footprints`` is a ``twin.raycast.Footprints`` holding every obstacle (people and the
    other robots as extra circles).
    """
    ox, oy = camera_origin(x_m, y_m, yaw_rad)
    nearest = []
    for k in range(3):
        hi, lo = SECTOR_EDGES_RAD[k], SECTOR_EDGES_RAD[k + 1]
        bearings = lo + (np.arange(RAYS_PER_SECTOR) + 0.5) * (hi - lo) / RAYS_PER_SECTOR
        nearest.append(float(footprints.cast(ox, oy, yaw_rad + bearings, range_m).min()))
    overall = min(nearest)
    return ViewLabel(tuple(math.isfinite(d) for d in nearest), tuple(nearest), overall, distance_bin(overall))  # type: ignore[arg-type]


def split_colour(rng: np.random.Generator, split: str) -> list[float]:
    bands = TEST_HUE_BANDS if split == "test" else tuple(b for b in range(HUE_BANDS) if b not in TEST_HUE_BANDS)
    band = bands[int(rng.integers(len(bands)))]
    hue = (band + rng.uniform(0.1, 0.9)) / HUE_BANDS
    r, g, b = colorsys.hsv_to_rgb(hue, rng.uniform(0.45, 0.95), rng.uniform(0.35, 0.9))
    return [round(r, 3), round(g, 3), round(b, 3)]


def random_layout(seed: int, split: str) -> Scenario:
    """One random scene as a validated scenario (retries with a derived seed when invalid)."""
    for attempt in range(50):
        rng = np.random.default_rng([seed, attempt])
        width, height = rng.uniform(1.2, 2.2), rng.uniform(1.2, 2.2)
        obstacles = []
        for i in range(int(rng.integers(3, 9))):
            common = {"id": f"o{i}", "x_m": float(rng.uniform(0.15, width - 0.15)), "y_m": float(rng.uniform(0.15, height - 0.15)),
                      "height_m": float(rng.uniform(0.05, 0.25)), "color": split_colour(rng, split)}
            if rng.uniform() < 0.5:
                obstacles.append({**common, "kind": "cylinder", "radius_m": float(rng.uniform(0.02, 0.1))})
            else:
                obstacles.append({**common, "kind": "box", "size_x_m": float(rng.uniform(0.04, 0.3)),
                                  "size_y_m": float(rng.uniform(0.04, 0.3)), "yaw_deg": float(rng.uniform(0, 180))})
        free = _free_points(rng, obstacles, width, height, 8)
        if len(free) < 8:
            continue
        n_robots = int(rng.integers(1, 4))
        n_people = int(rng.integers(0, 3))
        n_clutter = int(rng.integers(0, 5))
        robots = [{"id": i + 1, "start": {"x_m": free[i][0], "y_m": free[i][1], "yaw_deg": float(rng.uniform(0, 360))},
                   "home_charger": "dock"} for i in range(n_robots)]
        people = [{"id": f"person{i}", "radius_m": float(rng.uniform(0.05, 0.09)), "height_m": 0.3, "speed_mps": 0.05,
                   "path": {"kind": "loop", "waypoints_m": [list(free[3 + i]), [min(free[3 + i][0] + 0.2, width - 0.1), free[3 + i][1]]]}}
                  for i in range(n_people)]
        document = {
            "name": f"vit-{split}-{seed}", "seed": int(seed), "arena": {"width_m": float(width), "height_m": float(height)},
            "obstacles": obstacles,
            "chargers": [{"id": "dock", "pose": {"x_m": free[5][0], "y_m": free[5][1]}, "power_w": 2.5}],
            "robots": robots, "people": people,
            "drop_zones": [{"id": "bay", "x_m": free[6][0], "y_m": free[6][1], "size_x_m": 0.1, "size_y_m": 0.1}],
            "clutter": [{"id": f"c{i}", "position_m": [float(rng.uniform(0.1, width - 0.1)), float(rng.uniform(0.1, height - 0.1))],
                         "drop_zone": "bay"} for i in range(n_clutter)],
            "tasks": [],
        }
        try:
            return load_document(document, f"vit-dataset:{split}:{seed}")
        except ScenarioError:
            continue
    raise ScenarioError(f"vit-dataset:{split}:{seed}", "", "no valid random layout in 50 attempts")


def _free_points(rng, obstacles, width, height, count) -> list[tuple[float, float]]:
    from models.scenario import Obstacle

    shapes = [Obstacle(**{k: v for k, v in o.items() if k != "color"}) for o in obstacles]
    points: list[tuple[float, float]] = []
    for _ in range(500):
        if len(points) == count:
            break
        x, y = float(rng.uniform(0.12, width - 0.12)), float(rng.uniform(0.12, height - 0.12))
        if all(float(s.distance_to(x, y)) > 0.12 for s in shapes) and all(math.dist((x, y), q) > 0.2 for q in points):
            points.append((x, y))
    return points


def sample_poses(rng: np.random.Generator, scenario: Scenario, footprints, count: int) -> list[tuple[float, float, float]]:
    """Free poses for the camera robot: half face an obstacle from 4-60 cm, half anywhere."""
    poses: list[tuple[float, float, float]] = []
    w, h = scenario.arena.width_m, scenario.arena.height_m
    margin = EPUCK.body_radius_m + 0.01
    targets = [(o.x_m, o.y_m) for o in scenario.obstacles] + [(p.start[0], p.start[1]) for p in scenario.people]
    for _ in range(count * 50):
        if len(poses) == count:
            break
        if targets and rng.uniform() < 0.5:
            tx, ty = targets[int(rng.integers(len(targets)))]
            d = rng.uniform(0.08, 0.7)
            a = rng.uniform(0, 2 * math.pi)
            x, y = tx + d * math.cos(a), ty + d * math.sin(a)
            yaw = math.atan2(ty - y, tx - x) + rng.uniform(-0.5, 0.5)
        else:
            x, y, yaw = rng.uniform(margin, w - margin), rng.uniform(margin, h - margin), rng.uniform(-math.pi, math.pi)
        if float(footprints.distance(x, y)) > margin:
            poses.append((float(x), float(y), float((yaw + math.pi) % (2 * math.pi) - math.pi)))
    return poses


def render_split(split: str, layouts: int, poses_per_layout: int, seed: int = 0, progress: bool = True) -> dict[str, np.ndarray]:
    """Render one split; returns arrays ``images`` uint8 [N, 39, 52, 3], ``sectors`` [N, 3], ``distance_bin`` [N], ..."""
    import pybullet as p
    from tqdm import tqdm

    from twin.raycast import Footprints
    from twin.world import World, WorldConfig

    if split not in SPLIT_SEED_OFFSET:
        raise ScenarioError("vit-dataset", "split", f"must be one of {', '.join(SPLIT_SEED_OFFSET)}, got {split!r}")
    out: dict[str, list] = {k: [] for k in ("images", "sectors", "sector_nearest_m", "nearest_m", "distance_bin", "layout", "pose")}
    config = WorldConfig(camera_hz=5.0, camera_width_px=EPUCK.camera_width_px, camera_height_px=EPUCK.camera_height_px,
                         ir_noise=False, seed=seed)
    for k in tqdm(range(layouts), desc=f"render {split}", unit="layout", disable=not progress):
        layout_seed = SPLIT_SEED_OFFSET[split] + seed * 10_000 + k
        scenario = random_layout(layout_seed, split)
        footprints = Footprints.from_scenario(scenario, extra_circles=obstacle_circles(scenario, camera_robot=1))
        rng = np.random.default_rng([layout_seed, 7])
        with World(scenario, config) as world:
            body = world.robots[1].body.body_id
            cid = world.client_id
            z = p.getBasePositionAndOrientation(body, physicsClientId=cid)[0][2]
            for x, y, yaw in sample_poses(rng, scenario, footprints, poses_per_layout):
                p.resetBasePositionAndOrientation(body, [x, y, z], p.getQuaternionFromEuler([0, 0, yaw]), physicsClientId=cid)
                label = label_view(footprints, x, y, yaw)
                out["images"].append(world.camera_rgb(1))
                out["sectors"].append(label.sectors)
                out["sector_nearest_m"].append(label.sector_nearest_m)
                out["nearest_m"].append(label.nearest_m)
                out["distance_bin"].append(label.distance_bin)
                out["layout"].append(layout_seed)
                out["pose"].append((x, y, yaw))
    dtypes = {"images": np.uint8, "sectors": np.uint8, "sector_nearest_m": np.float32, "nearest_m": np.float32,
              "distance_bin": np.int64, "layout": np.int64, "pose": np.float32}
    return {k: np.asarray(v, dtype=dtypes[k]) for k, v in out.items()}


def write_dataset(out_dir: str | Path, train_layouts: int, val_layouts: int, test_layouts: int, poses_per_layout: int,
                  seed: int = 0, progress: bool = True) -> dict[str, int]:
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    counts = {}
    for split, layouts in (("train", train_layouts), ("val", val_layouts), ("test", test_layouts)):
        data = render_split(split, layouts, poses_per_layout, seed, progress)
        np.savez_compressed(out_dir / f"{split}.npz", **data)
        counts[split] = int(len(data["images"]))
    return counts


def main(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(
        prog="python -m ground vit-dataset",
        description="Render the obstacle detector's dataset with the twin's camera (52x39 RGB, TinyRenderer): random "
                    "layouts of boxes, cylinders, people, clutter and robots; labels from ground-truth geometry (obstacle "
                    f"within {DETECTION_RANGE_M} m in the left / centre / right sector, nearest-distance bin "
                    f"{', '.join(DISTANCE_BIN_NAMES)}). The test split uses unseen layouts and unseen colour hues.")
    parser.add_argument("--out", type=Path, default=Path("runs/vit_dataset"), help="folder for train.npz, val.npz, test.npz")
    parser.add_argument("--train-layouts", type=int, default=240, help="random layouts in the train split")
    parser.add_argument("--val-layouts", type=int, default=40, help="random layouts in the validation split")
    parser.add_argument("--test-layouts", type=int, default=60, help="random layouts in the test split")
    parser.add_argument("--poses-per-layout", type=int, default=24, help="camera poses rendered per layout")
    parser.add_argument("--seed", type=int, default=0, help="seed of the layouts and poses")
    parser.add_argument("--no-progress", action="store_true", help="no progress bar")
    logs.add_argument(parser)
    args = parser.parse_args(argv)
    logs.setup(args.log_level)
    for name in ("train_layouts", "val_layouts", "test_layouts", "poses_per_layout"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be >= 1")
    start = time.time()
    counts = write_dataset(args.out, args.train_layouts, args.val_layouts, args.test_layouts, args.poses_per_layout,
                           args.seed, not args.no_progress)
    print(f"wrote {', '.join(f'{k} {v} images' for k, v in counts.items())} to {args.out} in {time.time() - start:.0f} s")
    return 0
