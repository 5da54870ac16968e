# The second paper's world: a greenhouse grid of 10 x 10 cells with three rows of
# plants and one charging point. An e-puck starts anywhere free and must reach the
# charger by the shortest path. Cells are 12 cm, so the robot (7.1 cm) fits one cell.
name: greenhouse
description: Greenhouse with three rows of plants and one charging point (federated DQN paper).
seed: 0
# Where the arena's (0, 0) corner is on the map (GLOBAL_POSITION_INT, HOME_POSITION, map-drawn missions):
# a greenhouse campus near Wageningen. A scenario without one gets models.geo.DEFAULT_ORIGIN.
origin: {lat_deg: 51.98612, lon_deg: 5.66366, alt_m: 12.0}
arena: {width_m: 1.2, height_m: 1.2, wall_height_m: 0.06}
grid: {cell_m: 0.12}
obstacles:
  # Row A (column 2, rows 1-7), row B (column 5, rows 2-8), row C (column 8, rows 1-7).
  - {id: plant-a1, kind: cylinder, x_m: 0.30, y_m: 0.18, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-a2, kind: cylinder, x_m: 0.30, y_m: 0.30, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-a3, kind: cylinder, x_m: 0.30, y_m: 0.42, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-a4, kind: cylinder, x_m: 0.30, y_m: 0.54, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-a5, kind: cylinder, x_m: 0.30, y_m: 0.66, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-a6, kind: cylinder, x_m: 0.30, y_m: 0.78, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-a7, kind: cylinder, x_m: 0.30, y_m: 0.90, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-b1, kind: cylinder, x_m: 0.66, y_m: 0.30, radius_m: 0.035, height_m: 0.12, color: [0.25, 0.55, 0.15]}
  - {id: plant-b2, kind: cylinder, x_m: 0.66, y_m: 0.42, radius_m: 0.035, height_m: 0.12, color: [0.25, 0.55, 0.15]}
  - {id: plant-b3, kind: cylinder, x_m: 0.66, y_m: 0.54, radius_m: 0.035, height_m: 0.12, color: [0.25, 0.55, 0.15]}
  - {id: plant-b4, kind: cylinder, x_m: 0.66, y_m: 0.66, radius_m: 0.035, height_m: 0.12, color: [0.25, 0.55, 0.15]}
  - {id: plant-b5, kind: cylinder, x_m: 0.66, y_m: 0.78, radius_m: 0.035, height_m: 0.12, color: [0.25, 0.55, 0.15]}
  - {id: plant-b6, kind: cylinder, x_m: 0.66, y_m: 0.90, radius_m: 0.035, height_m: 0.12, color: [0.25, 0.55, 0.15]}
  - {id: plant-b7, kind: cylinder, x_m: 0.66, y_m: 1.02, radius_m: 0.035, height_m: 0.12, color: [0.25, 0.55, 0.15]}
  - {id: plant-c1, kind: cylinder, x_m: 1.02, y_m: 0.18, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-c2, kind: cylinder, x_m: 1.02, y_m: 0.30, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-c3, kind: cylinder, x_m: 1.02, y_m: 0.42, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-c4, kind: cylinder, x_m: 1.02, y_m: 0.54, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-c5, kind: cylinder, x_m: 1.02, y_m: 0.66, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-c6, kind: cylinder, x_m: 1.02, y_m: 0.78, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
  - {id: plant-c7, kind: cylinder, x_m: 1.02, y_m: 0.90, radius_m: 0.035, height_m: 0.12, color: [0.2, 0.6, 0.2]}
chargers:
  - {id: charger, pose: {x_m: 1.14, y_m: 1.14, yaw_deg: 90}, power_w: 2.5}
robots:
  - {id: 1, start: {x_m: 0.06, y_m: 0.06, yaw_deg: 90}, home_charger: charger, battery_wh: 5.0, soc_frac: 0.35}
  - {id: 2, start: {x_m: 0.54, y_m: 0.06, yaw_deg: 90}, home_charger: charger, battery_wh: 5.0, soc_frac: 0.6}
tasks:
  - {id: inspect-a4, kind: visit, position_m: [0.42, 0.54], service_s: 5}
  - {id: inspect-b2, kind: visit, position_m: [0.78, 0.42], service_s: 5}
  - {id: inspect-c6, kind: visit, position_m: [0.90, 0.78], service_s: 5}
  - {id: inspect-a1, kind: visit, position_m: [0.18, 0.18], service_s: 5}
