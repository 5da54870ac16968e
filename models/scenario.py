"""The scenario model: a YAML file loaded once into frozen, typed objects.

Every process (twin, agents, ground) loads the same file and gets equal objects. The
world frame is the arena's: x to the right (east), y up (north), z up, origin at the
arena's lower-left corner, angles counter-clockwise from +x. (MAVLink's local NED frame
is derived from it in ``models.frames``.)

A document looks like ``models/scenarios/warehouse.yaml``; field names carry their unit
(``x_m``, ``power_w``, ``battery_wh``, ``soc_frac``) and a value may also be written with
an explicit unit of the same dimension (``"30 cm"``). ``load_scenario`` accepts a path, a
shipped name (``warehouse``) or a generator spec (``random:<seed>[:<robots>]``).

``origin`` (optional: ``{lat_deg, lon_deg, alt_m}``) puts the arena's (0, 0) corner on the
map for ground stations (``models.geo``; ``DEFAULT_ORIGIN`` without one).

Validation is strict, and every error names the source, the field and the reason:
unknown keys, wrong types or units, out-of-range values, dangling references, a robot
or charger inside an obstacle, overlapping robots, and chargers, tasks or drop zones
that some robot cannot reach.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml

from models.constants import EPUCK
from models.errors import ScenarioError
from models.geo import DEFAULT_ORIGIN, GeoOrigin
from models.grid import INFLATION_MARGIN_M
from models.units import SUFFIX_DIMENSION, UnitError, parse_quantity

SCENARIO_DIR = Path(__file__).resolve().parent / "scenarios"


# ----------------------------------------------------------------------------- objects


@dataclass(frozen=True)
class Pose2D:
    x_m: float
    y_m: float
    yaw_deg: float = 0.0

    @property
    def yaw_rad(self) -> float:
        return math.radians(self.yaw_deg)

    @property
    def xy(self) -> tuple[float, float]:
        return (self.x_m, self.y_m)


@dataclass(frozen=True)
class Arena:
    width_m: float
    height_m: float
    wall_height_m: float = 0.08


@dataclass(frozen=True)
class Obstacle:
    """A static obstacle: ``kind`` is ``box`` (size_x_m x size_y_m, rotated by yaw_deg)
    or ``cylinder`` (radius_m)."""

    id: str
    kind: str
    x_m: float
    y_m: float
    height_m: float
    size_x_m: float = 0.0
    size_y_m: float = 0.0
    radius_m: float = 0.0
    yaw_deg: float = 0.0
    color: tuple[float, float, float] = (0.55, 0.45, 0.35)

    def distance_to(self, x: Any, y: Any) -> Any:
        """Distance [m] from point(s) to this obstacle's footprint (0 inside); numpy-friendly."""
        import numpy as np

        dx = np.asarray(x, dtype=float) - self.x_m
        dy = np.asarray(y, dtype=float) - self.y_m
        if self.kind == "cylinder":
            return np.maximum(np.hypot(dx, dy) - self.radius_m, 0.0)
        c, s = math.cos(math.radians(self.yaw_deg)), math.sin(math.radians(self.yaw_deg))
        lx = np.abs(c * dx + s * dy) - self.size_x_m / 2.0
        ly = np.abs(-s * dx + c * dy) - self.size_y_m / 2.0
        return np.hypot(np.maximum(lx, 0.0), np.maximum(ly, 0.0))


@dataclass(frozen=True)
class Charger:
    """A charging pad: serves one robot at a time at ``power_w`` while it sits on the pad."""

    id: str
    pose: Pose2D
    power_w: float
    pad_radius_m: float = 0.04


@dataclass(frozen=True)
class Robot:
    id: int  # MAVLink system id, 1..250
    start: Pose2D
    home_charger: str
    battery_wh: float = EPUCK.battery_capacity_wh
    soc_frac: float = 1.0


@dataclass(frozen=True)
class PersonPath:
    """``loop``: walk the waypoints in order, forever. ``random_walk``: pick seeded random
    free targets inside ``region`` (xmin, ymin, xmax, ymax) and walk to each in turn."""

    kind: str
    waypoints: tuple[tuple[float, float], ...] = ()
    region: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0)
    seed: int = 0


@dataclass(frozen=True)
class Person:
    """A moving obstacle, moved kinematically by the twin."""

    id: str
    shape: str  # "cylinder" or "box"
    radius_m: float
    height_m: float
    speed_mps: float
    path: PersonPath
    start: tuple[float, float]


@dataclass(frozen=True)
class DropZone:
    id: str
    x_m: float
    y_m: float
    size_x_m: float
    size_y_m: float

    def contains(self, x: float, y: float) -> bool:
        return abs(x - self.x_m) <= self.size_x_m / 2 and abs(y - self.y_m) <= self.size_y_m / 2


@dataclass(frozen=True)
class ClutterItem:
    id: str
    x_m: float
    y_m: float
    drop_zone: str


@dataclass(frozen=True)
class Task:
    """Work for one robot. ``visit``: go to (x, y) and stay ``service_s``. ``collect``:
    pick the clutter item up at (x, y) and drop it in ``drop_zone``."""

    id: str
    kind: str
    x_m: float
    y_m: float
    service_s: float = 0.0
    drop_zone: str | None = None
    clutter: str | None = None
    earliest_s: float = 0.0
    deadline_s: float | None = None


@dataclass(frozen=True)
class TariffPeriod:
    start_h: float
    end_h: float
    price_per_kwh: float


@dataclass(frozen=True)
class Tariff:
    """Time-of-use electricity price. Simulation time 0 is ``clock_start_h`` o'clock."""

    periods: tuple[TariffPeriod, ...]
    currency: str = "EUR"
    clock_start_h: float = 0.0

    def price_at(self, sim_time_s: float) -> float:
        """Price per kWh at a simulation time [s]."""
        hour = (self.clock_start_h + sim_time_s / 3600.0) % 24.0
        for period in self.periods:
            if period.start_h <= hour < period.end_h:
                return period.price_per_kwh
        return self.periods[-1].price_per_kwh


@dataclass(frozen=True)
class Scenario:
    name: str
    source: str
    arena: Arena
    cell_m: float
    obstacles: tuple[Obstacle, ...]
    chargers: tuple[Charger, ...]
    robots: tuple[Robot, ...]
    people: tuple[Person, ...] = ()
    drop_zones: tuple[DropZone, ...] = ()
    clutter: tuple[ClutterItem, ...] = ()
    tasks: tuple[Task, ...] = ()
    tariff: Tariff | None = None
    origin: GeoOrigin = DEFAULT_ORIGIN  # where the arena's (0, 0) corner is on the Earth (``models.geo``)
    seed: int = 0
    description: str = ""
    document: dict = field(default_factory=dict, compare=False, hash=False, repr=False)

    def charger(self, charger_id: str) -> Charger:
        return next(c for c in self.chargers if c.id == charger_id)

    def robot(self, robot_id: int) -> Robot:
        return next(r for r in self.robots if r.id == robot_id)

    def drop_zone(self, zone_id: str) -> DropZone:
        return next(z for z in self.drop_zones if z.id == zone_id)

    def robot_index(self, robot_id: int) -> int:
        """Position of a robot in the file: its bridge port is base port + this index."""
        return [r.id for r in self.robots].index(robot_id)

    def with_robots(self, count: int) -> "Scenario":
        """The same scenario with only its first ``count`` robots."""
        if not 1 <= count <= len(self.robots):
            raise ScenarioError(
                self.source, "robots", f"asked for {count} robots, the scenario has {len(self.robots)}"
            )
        from dataclasses import replace

        return replace(self, robots=self.robots[:count])

    @functools.cached_property
    def grid(self) -> "OccupancyGrid":  # noqa: F821 - imported lazily below
        """The occupancy grid inflated by the robot radius (computed once)."""
        from models.grid import OccupancyGrid

        return OccupancyGrid.from_scenario(self)


# ----------------------------------------------------------------------------- reading


class _Reader:
    """Walks one mapping of the document, tracking the dotted path for error messages."""

    def __init__(self, source: str, path: str, value: Any) -> None:
        self.source = source
        self.path = path
        if not isinstance(value, dict):
            self.fail(f"expected a mapping, got {type(value).__name__}")
        self.value: dict = value
        self.used: set[str] = set()

    def fail(self, reason: str, key: str | None = None) -> None:
        where = f"{self.path}.{key}" if key and self.path else (key or self.path)
        raise ScenarioError(self.source, where, reason)

    def child(self, key: str) -> str:
        return f"{self.path}.{key}" if self.path else key

    def has(self, key: str) -> bool:
        return key in self.value

    def raw(self, key: str, default: Any = ..., ) -> Any:
        self.used.add(key)
        if key not in self.value:
            if default is ...:
                self.fail("required field is missing", key)
            return default
        return self.value[key]

    def quantity(
        self,
        key: str,
        default: Any = ...,
        *,
        minimum: float | None = None,
        maximum: float | None = None,
        positive: bool = False,
    ) -> float:
        value = self.raw(key, default)
        if value is None and default is None:
            return None  # type: ignore[return-value]
        suffix = next((s for s in SUFFIX_DIMENSION if key.endswith(s)), None)
        if suffix is None:  # pragma: no cover - programming error
            raise AssertionError(f"field {key} has no unit suffix")
        dimension, unit_name = SUFFIX_DIMENSION[suffix]
        try:
            number = parse_quantity(value, dimension, unit_name)
        except UnitError as error:
            self.fail(str(error), key)
        if positive and number <= 0:
            self.fail(f"must be > 0, got {number:g} {unit_name}", key)
        if minimum is not None and number < minimum:
            self.fail(f"must be >= {minimum:g} {unit_name}, got {number:g}", key)
        if maximum is not None and number > maximum:
            self.fail(f"must be <= {maximum:g} {unit_name}, got {number:g}", key)
        return number

    def string(self, key: str, default: Any = ..., choices: tuple[str, ...] | None = None) -> str:
        value = self.raw(key, default)
        if value is None and default is None:
            return None  # type: ignore[return-value]
        if not isinstance(value, str) or not value:
            self.fail(f"expected a non-empty string, got {type(value).__name__} {value!r}", key)
        if choices and value not in choices:
            self.fail(f"must be one of {', '.join(choices)}; got {value!r}", key)
        return value

    def integer(self, key: str, default: Any = ..., minimum: int | None = None, maximum: int | None = None) -> int:
        value = self.raw(key, default)
        if isinstance(value, bool) or not isinstance(value, int):
            self.fail(f"expected an integer, got {type(value).__name__} {value!r}", key)
        if minimum is not None and value < minimum or maximum is not None and value > maximum:
            self.fail(f"must be in [{minimum}, {maximum}], got {value}", key)
        return value

    def items(self, key: str, default: Any = ...) -> list[tuple[str, Any]]:
        value = self.raw(key, default)
        if value is None:
            return []
        if not isinstance(value, list):
            self.fail(f"expected a list, got {type(value).__name__}", key)
        return [(f"{self.child(key)}[{i}]", item) for i, item in enumerate(value)]

    def point(self, key: str, default: Any = ...) -> tuple[float, float]:
        value = self.raw(key, default)
        if not isinstance(value, (list, tuple)) or len(value) != 2:
            self.fail("expected a point [x_m, y_m]", key)
        out = []
        for i, v in enumerate(value):
            try:
                out.append(parse_quantity(v, "length", "m"))
            except UnitError as error:
                self.fail(str(error), f"{key}[{i}]")
        return (out[0], out[1])

    def done(self) -> None:
        unknown = sorted(set(self.value) - self.used)
        if unknown:
            known = ", ".join(sorted(self.used))
            self.fail(f"unknown key {unknown[0]!r} (known here: {known})", unknown[0])


def _color(reader: _Reader, key: str, default: tuple[float, float, float]) -> tuple[float, float, float]:
    value = reader.raw(key, list(default))
    if not isinstance(value, (list, tuple)) or len(value) != 3 or not all(
        isinstance(v, (int, float)) and not isinstance(v, bool) and 0 <= v <= 1 for v in value
    ):
        reader.fail("expected an RGB triple of numbers in [0, 1]", key)
    return (float(value[0]), float(value[1]), float(value[2]))


def _pose(source: str, path: str, value: Any) -> Pose2D:
    r = _Reader(source, path, value)
    pose = Pose2D(r.quantity("x_m"), r.quantity("y_m"), r.quantity("yaw_deg", 0.0))
    r.done()
    return pose


def _unique(source: str, path: str, ids: list[Any], what: str) -> None:
    seen: set[Any] = set()
    for i, ident in enumerate(ids):
        if ident in seen:
            raise ScenarioError(source, f"{path}[{i}].id", f"duplicate {what} id {ident!r}")
        seen.add(ident)


def load_document(document: Any, source: str) -> Scenario:
    """Build and validate a scenario from an already-parsed YAML document."""
    top = _Reader(source, "", document)
    name = top.string("name")
    description = top.raw("description", "")
    if not isinstance(description, str):
        top.fail("expected a string", "description")
    seed = top.integer("seed", 0, minimum=0)

    a = _Reader(source, "arena", top.raw("arena"))
    arena = Arena(
        a.quantity("width_m", positive=True, maximum=100.0),
        a.quantity("height_m", positive=True, maximum=100.0),
        a.quantity("wall_height_m", 0.08, positive=True),
    )
    a.done()

    g = _Reader(source, "grid", top.raw("grid", {"cell_m": 0.05}))
    cell_m = g.quantity("cell_m", positive=True, maximum=1.0)
    g.done()
    if arena.width_m / cell_m > 1000 or arena.height_m / cell_m > 1000:
        top.fail("grid would have more than 1000 cells per side; use a larger cell_m", "grid.cell_m")

    obstacles = []
    for path, item in top.items("obstacles", []):
        r = _Reader(source, path, item)
        kind = r.string("kind", choices=("box", "cylinder"))
        common = dict(
            id=r.string("id"),
            kind=kind,
            x_m=r.quantity("x_m"),
            y_m=r.quantity("y_m"),
            height_m=r.quantity("height_m", 0.1, positive=True),
            color=_color(r, "color", (0.55, 0.45, 0.35)),
        )
        if kind == "box":
            obstacle = Obstacle(
                **common,
                size_x_m=r.quantity("size_x_m", positive=True),
                size_y_m=r.quantity("size_y_m", positive=True),
                yaw_deg=r.quantity("yaw_deg", 0.0),
            )
        else:
            obstacle = Obstacle(**common, radius_m=r.quantity("radius_m", positive=True))
        r.done()
        if not (0 <= obstacle.x_m <= arena.width_m and 0 <= obstacle.y_m <= arena.height_m):
            r.fail(f"obstacle {obstacle.id!r} centre ({obstacle.x_m:g}, {obstacle.y_m:g}) is outside the arena")
        obstacles.append(obstacle)
    _unique(source, "obstacles", [o.id for o in obstacles], "obstacle")

    chargers = []
    for path, item in top.items("chargers"):
        r = _Reader(source, path, item)
        chargers.append(
            Charger(
                id=r.string("id"),
                pose=_pose(source, r.child("pose"), r.raw("pose")),
                power_w=r.quantity("power_w", positive=True, maximum=1000.0),
                pad_radius_m=r.quantity("pad_radius_m", 0.04, positive=True, maximum=0.5),
            )
        )
        r.done()
    if not chargers:
        top.fail("a scenario needs at least one charger", "chargers")
    _unique(source, "chargers", [c.id for c in chargers], "charger")
    charger_ids = {c.id for c in chargers}

    robots = []
    for path, item in top.items("robots"):
        r = _Reader(source, path, item)
        robot = Robot(
            id=r.integer("id", minimum=1, maximum=250),
            start=_pose(source, r.child("start"), r.raw("start")),
            home_charger=r.string("home_charger"),
            battery_wh=r.quantity("battery_wh", EPUCK.battery_capacity_wh, positive=True, maximum=1000.0),
            soc_frac=r.quantity("soc_frac", 1.0, minimum=0.0, maximum=1.0),
        )
        r.done()
        if robot.home_charger not in charger_ids:
            r.fail(f"no charger with id {robot.home_charger!r} (chargers: {', '.join(sorted(charger_ids))})", "home_charger")
        robots.append(robot)
    if not robots:
        top.fail("a scenario needs at least one robot", "robots")
    _unique(source, "robots", [r.id for r in robots], "robot")

    drop_zones = []
    for path, item in top.items("drop_zones", []):
        r = _Reader(source, path, item)
        drop_zones.append(
            DropZone(
                r.string("id"),
                r.quantity("x_m"),
                r.quantity("y_m"),
                r.quantity("size_x_m", positive=True),
                r.quantity("size_y_m", positive=True),
            )
        )
        r.done()
    _unique(source, "drop_zones", [z.id for z in drop_zones], "drop zone")
    zone_ids = {z.id for z in drop_zones}

    clutter = []
    for path, item in top.items("clutter", []):
        r = _Reader(source, path, item)
        x, y = r.point("position_m")
        piece = ClutterItem(r.string("id"), x, y, r.string("drop_zone"))
        r.done()
        if piece.drop_zone not in zone_ids:
            r.fail(f"no drop zone with id {piece.drop_zone!r}", "drop_zone")
        clutter.append(piece)
    _unique(source, "clutter", [c.id for c in clutter], "clutter item")
    clutter_by_id = {c.id: c for c in clutter}

    people = []
    for path, item in top.items("people", []):
        r = _Reader(source, path, item)
        pid = r.string("id")
        shape = r.string("shape", "cylinder", choices=("cylinder", "box"))
        radius = r.quantity("radius_m", 0.08, positive=True, maximum=1.0)
        height = r.quantity("height_m", 0.3, positive=True)
        speed = r.quantity("speed_mps", 0.05, positive=True, maximum=2.0)
        p = _Reader(source, r.child("path"), r.raw("path"))
        kind = p.string("kind", choices=("loop", "random_walk"))
        if kind == "loop":
            pts = []
            for wpath, wp in p.items("waypoints_m"):
                if not isinstance(wp, (list, tuple)) or len(wp) != 2:
                    raise ScenarioError(source, wpath, "expected a point [x_m, y_m]")
                try:
                    pts.append((parse_quantity(wp[0], "length", "m"), parse_quantity(wp[1], "length", "m")))
                except UnitError as error:
                    raise ScenarioError(source, wpath, str(error)) from None
            if len(pts) < 2:
                p.fail("a loop needs at least two waypoints", "waypoints_m")
            person_path = PersonPath("loop", waypoints=tuple(pts))
            start = pts[0]
        else:
            reg = p.raw("region_m")
            if not isinstance(reg, (list, tuple)) or len(reg) != 4:
                p.fail("expected [xmin, ymin, xmax, ymax] in m", "region_m")
            try:
                region = tuple(parse_quantity(v, "length", "m") for v in reg)
            except UnitError as error:
                p.fail(str(error), "region_m")
            if not (region[0] < region[2] and region[1] < region[3]):
                p.fail("region must have xmin < xmax and ymin < ymax", "region_m")
            person_path = PersonPath("random_walk", region=region, seed=p.integer("seed", 0, minimum=0))  # type: ignore[arg-type]
            start = ((region[0] + region[2]) / 2, (region[1] + region[3]) / 2)
            if p.has("start_m"):
                start = p.point("start_m")
        p.done()
        r.done()
        for px, py in (person_path.waypoints or (start,)):
            if not (0 <= px <= arena.width_m and 0 <= py <= arena.height_m):
                r.fail(f"person {pid!r} point ({px:g}, {py:g}) is outside the arena", "path")
        people.append(Person(pid, shape, radius, height, speed, person_path, start))
    _unique(source, "people", [p.id for p in people], "person")

    tasks = []
    task_items = top.items("tasks", None)
    for path, item in task_items:
        r = _Reader(source, path, item)
        kind = r.string("kind", "visit", choices=("visit", "collect"))
        tid = r.string("id")
        common = dict(
            service_s=r.quantity("service_s", 0.0, minimum=0.0),
            earliest_s=r.quantity("earliest_s", 0.0, minimum=0.0),
            deadline_s=r.quantity("deadline_s", None, positive=True),
        )
        if kind == "collect":
            cid = r.string("clutter")
            if cid not in clutter_by_id:
                r.fail(f"no clutter item with id {cid!r}", "clutter")
            piece = clutter_by_id[cid]
            task = Task(tid, "collect", piece.x_m, piece.y_m, clutter=cid, drop_zone=piece.drop_zone, **common)
        else:
            x, y = r.point("position_m")
            task = Task(tid, "visit", x, y, **common)
        r.done()
        if task.deadline_s is not None and task.deadline_s < task.earliest_s:
            r.fail("deadline_s is before earliest_s", "deadline_s")
        tasks.append(task)
    if not top.has("tasks"):  # every clutter item is a collect task by default
        tasks = [Task(f"collect-{c.id}", "collect", c.x_m, c.y_m, clutter=c.id, drop_zone=c.drop_zone) for c in clutter]
    _unique(source, "tasks", [t.id for t in tasks], "task")

    tariff = None
    if top.has("tariff"):
        t = _Reader(source, "tariff", top.raw("tariff"))
        periods = []
        for path, item in t.items("periods"):
            pr = _Reader(source, path, item)
            periods.append(
                TariffPeriod(
                    pr.quantity("start_h", minimum=0.0, maximum=24.0),
                    pr.quantity("end_h", minimum=0.0, maximum=24.0),
                    _price(pr),
                )
            )
            pr.done()
            if periods[-1].end_h <= periods[-1].start_h:
                pr.fail("end_h must be after start_h", "end_h")
        periods.sort(key=lambda q: q.start_h)
        if not periods or periods[0].start_h != 0 or periods[-1].end_h != 24 or any(
            a.end_h != b.start_h for a, b in zip(periods, periods[1:])
        ):
            t.fail("periods must cover 0 h to 24 h without gaps or overlaps", "periods")
        tariff = Tariff(tuple(periods), t.string("currency", "EUR"), t.quantity("clock_start_h", 0.0, minimum=0.0, maximum=24.0))
        t.done()
    origin = DEFAULT_ORIGIN
    if top.has("origin"):
        o = _Reader(source, "origin", top.raw("origin"))
        origin = GeoOrigin(o.quantity("lat_deg", minimum=-85.0, maximum=85.0), o.quantity("lon_deg", minimum=-180.0, maximum=180.0),
                           o.quantity("alt_m", 0.0, minimum=-500.0, maximum=9000.0))
        o.done()
    top.done()

    scenario = Scenario(
        name=name,
        source=source,
        arena=arena,
        cell_m=cell_m,
        obstacles=tuple(obstacles),
        chargers=tuple(chargers),
        robots=tuple(robots),
        people=tuple(people),
        drop_zones=tuple(drop_zones),
        clutter=tuple(clutter),
        tasks=tuple(tasks),
        tariff=tariff,
        origin=origin,
        seed=seed,
        description=description,
        document=document,
    )
    _check_geometry(scenario)
    return scenario


def _price(reader: _Reader) -> float:
    value = reader.raw("price_per_kwh")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or value < 0:
        reader.fail(f"expected a non-negative number (currency per kWh), got {value!r}", "price_per_kwh")
    return float(value)


PERSON_PATH_SPACING_M = 0.02  # [m] between the samples of a person's straight walk


def segment_blocker(obstacles: tuple[Obstacle, ...], start: tuple[float, float], end: tuple[float, float],
                    radius_m: float, *, arena: Arena | None = None, spacing_m: float = PERSON_PATH_SPACING_M,
                    end_sample: bool = True, interpolation: str = "fraction",
                    touching_blocks: bool = False) -> tuple[float, float, str] | None:
    """The person-path clearance check: where a disc of ``radius_m`` walking straight from
    ``start`` to ``end`` [m] first comes too close to the static geometry.

    The segment is sampled at ``max(2, int(length / spacing_m) + end_sample)`` points,
    both ends included. Returns ``(x, y, what)`` for the first blocked sample (``what`` is
    "the arena wall" or "obstacle '<id>'", the wall checked first), or ``None`` when the
    walk is clear. Two callers, two historical variants, kept exactly (each parameter
    names one difference):

    * the scenario validation (``_check_geometry``): the defaults; ``arena`` given, so a
      sample closer than ``radius_m`` to the wall is blocked too;
    * a random-walk person choosing its next target (``twin.people``): ``end_sample=False``
      (one sample fewer), ``interpolation="linspace"`` (``numpy.linspace`` points instead
      of ``start + (end - start) * k / (n - 1)``, which rounds differently),
      ``touching_blocks=True`` (an obstacle exactly ``radius_m`` away blocks; the
      validation lets it pass) and no ``arena`` (walls not checked).
    """
    import numpy as np

    (x0, y0), (x1, y1) = start, end
    steps = max(2, int(math.dist(start, end) / spacing_m) + (1 if end_sample else 0))
    if interpolation == "linspace":
        xs, ys = np.linspace(x0, x1, steps), np.linspace(y0, y1, steps)
    elif interpolation == "fraction":
        k = np.arange(steps)
        xs, ys = x0 + (x1 - x0) * k / (steps - 1), y0 + (y1 - y0) * k / (steps - 1)
    else:
        raise ValueError(f"interpolation must be 'fraction' or 'linspace', got {interpolation!r}")
    hits = []
    if arena is not None:
        inside = ((radius_m <= xs) & (xs <= arena.width_m - radius_m)
                  & (radius_m <= ys) & (ys <= arena.height_m - radius_m))
        hits.append(("the arena wall", ~inside))
    for obstacle in obstacles:
        gap = obstacle.distance_to(xs, ys)
        hits.append((f"obstacle {obstacle.id!r}", ~(gap > radius_m) if touching_blocks else gap < radius_m))
    if not hits:
        return None
    blocked = np.logical_or.reduce([h for _, h in hits])
    if not blocked.any():
        return None
    first = int(np.argmax(blocked))
    what = next(name for name, h in hits if h[first])
    return (float(xs[first]), float(ys[first]), what)


def _check_geometry(s: Scenario) -> None:
    """Placement and reachability checks that need the whole scenario."""
    radius = EPUCK.body_radius_m
    src = s.source

    def blocker(x: float, y: float, clearance: float) -> str | None:
        if not (clearance <= x <= s.arena.width_m - clearance and clearance <= y <= s.arena.height_m - clearance):
            return "the arena wall"
        for obstacle in s.obstacles:
            if float(obstacle.distance_to(x, y)) < clearance:
                return f"obstacle {obstacle.id!r}"
        return None

    for i, robot in enumerate(s.robots):
        hit = blocker(robot.start.x_m, robot.start.y_m, radius)
        if hit:
            raise ScenarioError(
                src, f"robots[{i}].start",
                f"robot {robot.id} at ({robot.start.x_m:g}, {robot.start.y_m:g}) is inside {hit} (body radius {radius:g} m)",
            )
        for j in range(i):
            other = s.robots[j]
            gap = math.dist(robot.start.xy, other.start.xy)
            if gap < 2 * radius:
                raise ScenarioError(
                    src, f"robots[{i}].start",
                    f"robot {robot.id} overlaps robot {other.id}: centres {gap:.3f} m apart, need >= {2 * radius:.3f} m",
                )
    for i, charger in enumerate(s.chargers):
        hit = blocker(charger.pose.x_m, charger.pose.y_m, radius)
        if hit:
            raise ScenarioError(
                src, f"chargers[{i}].pose",
                f"charger {charger.id!r} at ({charger.pose.x_m:g}, {charger.pose.y_m:g}) is inside {hit}: a robot cannot sit on it",
            )

    for i, person in enumerate(s.people):
        if person.path.kind == "random_walk":
            hit = blocker(*person.start, person.radius_m)
            if hit:
                raise ScenarioError(
                    src, f"people[{i}].path",
                    f"person {person.id!r} would start at ({person.start[0]:g}, {person.start[1]:g}), inside {hit} "
                    f"(radius {person.radius_m:g} m): it could never walk away; move the region or give start_m",
                )
            continue
        points = list(person.path.waypoints) + [person.path.waypoints[0]]
        for (x0, y0), (x1, y1) in zip(points, points[1:]):
            blocked = segment_blocker(s.obstacles, (x0, y0), (x1, y1), person.radius_m, arena=s.arena)
            if blocked:
                x, y, hit = blocked
                raise ScenarioError(
                    src, f"people[{i}].path.waypoints_m",
                    f"person {person.id!r} walks through {hit} near ({x:.2f}, {y:.2f}) on its way from "
                    f"({x0:g}, {y0:g}) to ({x1:g}, {y1:g}) (radius {person.radius_m:g} m)",
                )

    stand = radius + INFLATION_MARGIN_M  # a task point is where the robot's centre must get to
    for i, task in enumerate(s.tasks):
        hit = blocker(task.x_m, task.y_m, stand)
        if hit:
            what = f"its clutter item {task.clutter!r}" if task.kind == "collect" else "its point"
            raise ScenarioError(
                src, f"tasks[{i}]",
                f"task {task.id!r}: {what} at ({task.x_m:g}, {task.y_m:g}) is closer than {stand:g} m to {hit}: "
                f"a robot (body radius {radius:g} m) cannot stand there",
            )

    grid = s.grid
    targets: list[tuple[str, str, tuple[float, float]]] = []
    targets += [(f"chargers[{i}]", f"charger {c.id!r}", c.pose.xy) for i, c in enumerate(s.chargers)]
    targets += [(f"tasks[{i}]", f"task {t.id!r}", (t.x_m, t.y_m)) for i, t in enumerate(s.tasks)]
    targets += [(f"drop_zones[{i}]", f"drop zone {z.id!r}", (z.x_m, z.y_m)) for i, z in enumerate(s.drop_zones)]
    for i, robot in enumerate(s.robots):
        if not grid.is_free_xy(*robot.start.xy):
            raise ScenarioError(src, f"robots[{i}].start", f"robot {robot.id} starts on a blocked grid cell")
        field_m = grid.distance_field(robot.start.xy)
        for where, what, xy in targets:
            if not grid.in_bounds_xy(*xy):
                raise ScenarioError(src, where, f"{what} at ({xy[0]:g}, {xy[1]:g}) is outside the arena")
            cell = grid.cell_of(*xy)
            if not math.isfinite(field_m[cell]):
                reason = (
                    "lies on a cell blocked by an obstacle or wall (after inflation by the robot radius)"
                    if grid.occupied[cell]
                    else "is walled off: no free path leads there"
                )
                raise ScenarioError(
                    src, where,
                    f"{what} at ({xy[0]:g}, {xy[1]:g}) is unreachable from robot {robot.id}: it {reason}",
                )


# ----------------------------------------------------------------------------- entry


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

