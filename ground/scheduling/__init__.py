"""The fleet scheduler: MOPFOA (first paper, sect. 4.1 eq. 1-8) with recharge planning (sect. 4.4).

Reading order, one idea per module:

- ``energy``: the energy/motion model (J/m, J/rad, W idle, charge efficiency, speeds),
  analytic from ``models.constants``; ``calibrate`` fits it in the pybullet twin.
- ``instance``: a scenario as arrays (shortest-path distances and headings between all
  stops, from the grid's distance fields), and the benchmark's instance generator.
- ``decoder``: random keys -> one ordered task list per robot -> the four objectives
  (makespan, path, energy, idle) and two constraints (lateness, reserve violation),
  vectorised; ``recharge``: the scalar simulator that inserts charging stops.
- ``problem``: the budget-enforcing ``Evaluator`` and the pymoo ``SchedulingProblem``.
- ``archive``: constrained Pareto dominance and the bounded Pareto archive.
- ``mopfoa``: the paper's algorithm on random keys (``mopfoa-paper``), every
  interpretation of the paper in its docstring; ``mopfoa_routes``: the default
  scheduler (``mopfoa``), the same phases on routes, every departure in its docstring;
  ``routes``: the route moves and constructions it uses.
- ``baselines`` (OOA, HBO, random search, NSGA-II, AGE-MOEA, SMS-EMOA, MOEA/D),
  ``heuristics`` (greedy, sequential auction), ``algorithms`` (all of them by name);
  ``vrp_reference``: PyVRP's shortest total path, the bench's reference for ``path_m``.
- ``indicators`` (hypervolume, IGD+), ``selection`` (weights, knee), ``missions``
  (MAVLink mission items), ``plotting`` (front PNG), ``bench`` and ``cli``.
"""
