"""A single-objective reference for ``path_m``: the instance as a vehicle-routing problem for PyVRP.

PyVRP (Wouters et al., "PyVRP: a high-performance VRP solver package", INFORMS Journal on
Computing 36(4), 2024; hybrid genetic search after Vidal 2022) is a dev/bench dependency
only (``pip install pyvrp==0.14.1``, imported here lazily). The model:

- every robot is a vehicle (one vehicle type each, one available) starting at its own
  depot, the robot's start node; routes are open: the way back to the depot costs 0,
  as a robot's path ends with its last task in ``decoder``;
- every task is one client. A collect task's pick-up and drop are one job in this
  project's model (its drop right after its pick-up, ``instance``), so it needs no
  pick-up/delivery pair: the edge *into* a task costs the drive to its start plus the
  drive inside the job (to its drop zone), and the edges *out of* it start where it
  ends (the drop zone). The matrix is therefore asymmetric, and a route's distance is
  exactly the ``path_m`` the decoder gives that route without charging;
- distances are the instance's shortest-path matrix, in integer millimetres.

Left out, because PyVRP cannot express them the way the decoder does: batteries and
charging detours (the decoder inserts those), turn times, earliest starts and deadlines.
So PyVRP solves a relaxation: its distance is (up to its optimality gap) a lower bound on
the ``path_m`` of any schedule, feasible or not, and ``pyvrp_gap`` = MOPFOA's shortest
feasible ``path_m`` / PyVRP's distance includes what charging detours and deadlines cost.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ground.scheduling.errors import SchedulingError
from ground.scheduling.instance import Instance

MM_PER_M = 1000
DEFAULT_ITERATIONS = 2000  # PyVRP iterations (its hybrid genetic search), a fixed limit so runs repeat


@dataclass(frozen=True)
class VrpReference:
    path_m: float  # PyVRP's total distance [m]
    routes: list[list[int]]  # task indices per robot
    iterations: int
    runtime_s: float


def _pyvrp():
    try:
        import pyvrp
        import pyvrp.stop
    except ImportError as error:
        raise SchedulingError("the PyVRP reference needs pyvrp: pip install pyvrp==0.14.1 "
                              "(or the project's dev extra)") from error
    return pyvrp


def solve_path(inst: Instance, seed: int = 0, iterations: int = DEFAULT_ITERATIONS) -> VrpReference:
    """PyVRP's shortest total distance for ``inst`` (see the module docstring)."""
    pyvrp = _pyvrp()
    S, E = inst.task_start_node, inst.task_end_node
    D = inst.distance_m
    R, n = inst.n_robots, inst.n_tasks
    xy_mm = np.round(inst.node_xy_m * MM_PER_M).astype(int)
    model = pyvrp.Model()
    depots = []
    for r in range(R):
        x, y = xy_mm[inst.robot_node[r]]
        depots.append(model.add_depot(model.add_location(int(x), int(y), name=f"robot {r}"), name=f"robot {r}"))
    for r in range(R):
        model.add_vehicle_type(num_available=1, start_depot=depots[r], end_depot=depots[r], name=f"robot {r}")
    clients = []
    for k in range(n):
        x, y = xy_mm[S[k]]
        clients.append(model.add_client(model.add_location(int(x), int(y), name=f"task {k}"), name=f"task {k}"))
    locations = model.locations
    job_m = D[S, E]
    mm = lambda metres: int(round(metres * MM_PER_M))  # noqa: E731
    # locations: depots first (one per robot), then tasks, in the order added
    for a in range(R + n):
        for b in range(R + n):
            if a == b:
                continue
            if b < R:
                metres = 0.0  # open routes: back to any depot is free (only its own is used)
            else:
                k = b - R
                origin = inst.robot_node[a] if a < R else E[a - R]
                metres = D[origin, S[k]] + job_m[k]
            model.add_edge(locations[a], locations[b], distance=mm(metres))
    result = model.solve(stop=pyvrp.stop.MaxIterations(iterations), seed=seed, display=False, collect_stats=False)
    best = result.best
    if not best.is_feasible():
        raise SchedulingError(f"{inst.scenario.source}: PyVRP found no feasible route set")
    routes: list[list[int]] = [[] for _ in range(R)]
    for route in best.routes():
        routes[route.vehicle_type()] = [int(a.idx) for a in route.schedule() if a.is_client()]
    if sorted(k for route in routes for k in route) != list(range(n)):
        raise SchedulingError(f"{inst.scenario.source}: PyVRP's routes do not visit every task once")
    path_m = float(sum(job_m[route].sum() + (D[inst.robot_node[r], S[route[0]]] if route else 0.0)
                       + sum(D[E[a], S[b]] for a, b in zip(route, route[1:])) for r, route in enumerate(routes)))
    return VrpReference(path_m, routes, int(result.num_iterations), float(result.runtime))
