# The first paper's decluttering task: a small warehouse with two aisles of shelves,
# clutter to collect into two drop zones, two chargers and two people walking about.
name: warehouse
description: Warehouse decluttering with shelves, clutter, two chargers and walking people (PDQN + MOPFOA paper).
seed: 0
arena: {width_m: 3.0, height_m: 2.0}
grid: {cell_m: 0.05}
obstacles:
  - {id: shelf-a, kind: box, x_m: 1.0, y_m: 0.65, size_x_m: 1.0, size_y_m: 0.12, height_m: 0.15, color: [0.45, 0.3, 0.2]}
  - {id: shelf-b, kind: box, x_m: 1.0, y_m: 1.35, size_x_m: 1.0, size_y_m: 0.12, height_m: 0.15, color: [0.45, 0.3, 0.2]}
  - {id: shelf-c, kind: box, x_m: 2.25, y_m: 0.65, size_x_m: 0.8, size_y_m: 0.12, height_m: 0.15, color: [0.5, 0.35, 0.2]}
  - {id: shelf-d, kind: box, x_m: 2.25, y_m: 1.35, size_x_m: 0.8, size_y_m: 0.12, height_m: 0.15, color: [0.5, 0.35, 0.2]}
  - {id: bin, kind: cylinder, x_m: 0.25, y_m: 1.0, radius_m: 0.06, height_m: 0.12, color: [0.3, 0.3, 0.7]}
  - {id: crate, kind: box, x_m: 1.65, y_m: 1.85, size_x_m: 0.2, size_y_m: 0.2, yaw_deg: 20, height_m: 0.1, color: [0.7, 0.55, 0.3]}
chargers:
  - {id: dock-west, pose: {x_m: 0.12, y_m: 0.12, yaw_deg: 180}, power_w: 2.5}
  - {id: dock-east, pose: {x_m: 2.88, y_m: 1.88, yaw_deg: 0}, power_w: 2.5}
robots:
  - {id: 1, start: {x_m: 0.45, y_m: 0.85, yaw_deg: 0}, home_charger: dock-west, soc_frac: 0.9}
  - {id: 2, start: {x_m: 0.45, y_m: 1.0, yaw_deg: 0}, home_charger: dock-west, soc_frac: 0.8}
  - {id: 3, start: {x_m: 0.45, y_m: 1.15, yaw_deg: 0}, home_charger: dock-east, soc_frac: 0.7}
  - {id: 4, start: {x_m: 2.75, y_m: 0.85, yaw_deg: 180}, home_charger: dock-east, soc_frac: 0.85}
  - {id: 5, start: {x_m: 2.75, y_m: 1.0, yaw_deg: 180}, home_charger: dock-east, soc_frac: 0.75}
  - {id: 6, start: {x_m: 2.75, y_m: 1.15, yaw_deg: 180}, home_charger: dock-west, soc_frac: 0.65}
  - {id: 7, start: {x_m: 0.45, y_m: 0.40, yaw_deg: 0}, home_charger: dock-west, soc_frac: 0.8}
  - {id: 8, start: {x_m: 2.45, y_m: 1.62, yaw_deg: 180}, home_charger: dock-east, soc_frac: 0.7}
drop_zones:
  - {id: bay-north, x_m: 0.2, y_m: 1.8, size_x_m: 0.3, size_y_m: 0.3}
  - {id: bay-south, x_m: 2.8, y_m: 0.2, size_x_m: 0.3, size_y_m: 0.3}
clutter:
  - {id: box-1, position_m: [0.9, 0.3], drop_zone: bay-south}
  - {id: box-2, position_m: [1.5, 1.0], drop_zone: bay-north}
  - {id: box-3, position_m: [2.3, 1.7], drop_zone: bay-north}
  - {id: box-4, position_m: [2.0, 0.35], drop_zone: bay-south}
  - {id: box-5, position_m: [0.6, 1.65], drop_zone: bay-north}
  - {id: box-6, position_m: [2.6, 1.0], drop_zone: bay-south}
people:
  - id: walker
    radius_m: 0.07
    height_m: 0.3
    speed_mps: 0.06
    path: {kind: loop, waypoints_m: [[1.2, 1.0], [2.5, 1.0]]}
  - id: picker
    radius_m: 0.07
    height_m: 0.3
    speed_mps: 0.04
    path: {kind: random_walk, region_m: [1.2, 0.15, 2.7, 0.45], seed: 3}
tasks:
  - {id: collect-box-1, kind: collect, clutter: box-1, service_s: 2}
  - {id: collect-box-2, kind: collect, clutter: box-2, service_s: 2}
  - {id: collect-box-3, kind: collect, clutter: box-3, service_s: 2}
  - {id: collect-box-4, kind: collect, clutter: box-4, service_s: 2}
  - {id: collect-box-5, kind: collect, clutter: box-5, service_s: 2}
  - {id: collect-box-6, kind: collect, clutter: box-6, service_s: 2}
  - {id: inspect-aisle, kind: visit, position_m: [1.6, 1.0], service_s: 3}
  - {id: inspect-shelf-c, kind: visit, position_m: [2.25, 0.4], service_s: 3}
tariff:
  currency: EUR
  clock_start_h: 6.0
  periods:
    - {start_h: 0, end_h: 7, price_per_kwh: 0.12}
    - {start_h: 7, end_h: 17, price_per_kwh: 0.25}
    - {start_h: 17, end_h: 21, price_per_kwh: 0.35}
    - {start_h: 21, end_h: 24, price_per_kwh: 0.12}
