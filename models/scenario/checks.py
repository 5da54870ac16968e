"""The checks that need the whole scenario: placement, clearance and reachability.

``check_geometry`` runs last in ``load_document``: a robot, charger or task point inside
an obstacle or the wall, overlapping robots, a person walking through static geometry,
and chargers, tasks or drop zones some robot cannot reach are errors (``ScenarioError``,
naming the field).
"""

from __future__ import annotations

import math

from models.constants import EPUCK
from models.errors import ScenarioError
from models.grid import INFLATION_MARGIN_M
from models.scenario.types import Arena, Obstacle, Scenario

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

    * the scenario validation (``check_geometry``): the defaults; ``arena`` given, so a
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


def check_geometry(s: Scenario) -> None:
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
