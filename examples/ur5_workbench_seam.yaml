# A UR5 on a mobile base welds a 7.8 m seam along the edges of two workbenches that meet
# in an L, with its tool pointing straight down (a pose task). Clutter: a pillar at the
# corner, a tool cabinet and a trolley on the aisle side, a shelf over the far end.
version: 1
name: ur5_workbench_seam
description: >
  UR5 (example-robot-data) on a 0.6 m high mobile base, arm base 0.75 m above the floor,
  following a seam 2 cm above the bench tops (z = 0.87 m), tool z axis pointing down,
  along the south edge of bench A and the east edge of bench B.
seed: 0

robot:
  plugin: pinocchio
  params:
    robot: ur5
    task: pose
    mount: {xyz_m: [0.0, 0.0, 0.75]}
  footprint: {length_m: 0.7, width_m: 0.55, height_m: 0.6}

collision:
  plugin: coal          # the UR5's collision meshes

environment:
  floor_region:
    polygon: [[-1.5, -2.5], [7.0, -2.5], [7.0, 4.5], [-1.5, 4.5]]
  floor_collision: true
  obstacles:
    - {kind: box, name: bench A, center: [2.0, 0.0, 0.425], size: [4.0, 0.8, 0.85]}
    - {kind: box, name: bench B, center: [4.4, 1.6, 0.425], size: [0.8, 4.0, 0.85]}
    - {kind: cylinder, name: pillar, center: [5.35, -0.95, 1.5], radius: 0.2, length: 3.0}
    - {kind: box, name: cabinet, center: [1.6, -1.35, 0.6], size: [0.8, 0.4, 1.2]}
    - {kind: box, name: trolley, center: [3.1, -1.25, 0.45], size: [0.5, 0.5, 0.9]}
    - {kind: box, name: shelf, center: [5.35, 3.0, 1.35], size: [0.3, 1.2, 0.06]}

task:
  polyline: [[0.3, -0.25, 0.87], [4.55, -0.25, 0.87], [4.55, 3.3, 0.87]]
  tool_rpy: [3.141592653589793, 0.0, 0.0]

encoder:
  plugin: octree
  params: {cell_size_m: 0.05}

capability:
  continuity_gain_rad_per_m: 20.0   # a 0.85 m arm turns its wrist fast near singularities

optimizer:
  plugin: nelder_mead
  params: {n_starts: 1, initial_step: 0.15, xatol: 0.005}

planner:
  kind: dp
  n_states: 3
  evaluations_per_state: 40
  screening_points: 16
  optimize_yaw: false

output:
  figures: true
