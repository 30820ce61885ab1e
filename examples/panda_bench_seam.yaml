# A Franka Panda (7 joints) on a mobile base follows a 3.2 m seam on a bench with its
# hand pointing down: a redundant arm, whose IK solution set at a pose is a continuum;
# baseloc samples 8 well-spread branches of it and tracks them along the path.
version: 1
name: panda_bench_seam
description: >
  Panda (example-robot-data, fingers locked) on a 0.55 m mobile base, arm base 0.7 m above
  the floor, following a seam 2 cm above a 0.8 m bench (z = 0.82 m), hand pointing down;
  a column and a parts bin stand on the aisle side, a fixture sits on the bench.
seed: 0

robot:
  plugin: pinocchio
  params:
    robot: panda
    task: pose
    mount: {xyz_m: [0.0, 0.0, 0.7]}
  footprint: {length_m: 0.6, width_m: 0.5, height_m: 0.55}

collision:
  plugin: coal

environment:
  floor_region:
    polygon: [[-1.0, -2.0], [4.5, -2.0], [4.5, 2.0], [-1.0, 2.0]]
  floor_collision: true
  obstacles:
    - {kind: box, name: bench, center: [1.75, 0.0, 0.4], size: [3.7, 0.7, 0.8]}
    - {kind: cylinder, name: column, center: [1.2, -1.05, 1.25], radius: 0.15, length: 2.5}
    - {kind: box, name: parts bin, center: [2.6, -1.35, 0.3], size: [0.5, 0.4, 0.6]}
    - {kind: box, name: fixture, center: [1.9, 0.25, 0.9], size: [0.3, 0.3, 0.2]}

task:
  polyline: [[0.15, -0.2, 0.82], [1.7, -0.2, 0.82], [1.7, -0.05, 0.82], [3.35, -0.05, 0.82]]
  tool_rpy: [3.141592653589793, 0.0, 0.0]

encoder:
  plugin: octree
  params: {cell_size_m: 0.05}

capability:
  continuity_gain_rad_per_m: 20.0

optimizer:
  plugin: nelder_mead
  params: {n_starts: 1, initial_step: 0.15, xatol: 0.005}

planner:
  kind: dp
  n_states: 3
  evaluations_per_state: 40
  screening_points: 16

output:
  figures: true
