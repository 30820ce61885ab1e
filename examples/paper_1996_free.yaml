# The obstacle-free variant of the simulation study of "Locationing of telemanipulator based on task capability"
# (KAIST, mid-1990s), reconstructed. The paper's figures (robot, obstacles) are lost; what
# is ours and why is written down in docs/paper_scenario.md.
version: 1
name: paper_1996_free
description: >
  Wenger's orthogonal cuspidal 3R arm (span 4.5 m) on a mobile base follows the paper's
  polyline (45, 31.25) -> (25, 31.25) -> (25, 23.25) m at shoulder height (1.2 m), through
  a cluttered hall of our own design: cabinets, pillars, a machine, a low table, a rack and
  a pipe at arm height.
seed: 0

robot:
  plugin: analytic_3r
  params:
    preset: wenger_orthogonal   # d2 = 1, d3 = 2, d4 = 1.5, r2 = 1, r3 = 0 m
    link_radius_m: 0.1
    mount: {xyz_m: [0.0, 0.0, 1.2]}   # shoulder 1.2 m above the floor
  footprint: {length_m: 1.2, width_m: 0.9, height_m: 0.6}

collision:
  plugin: primitives

environment:
  floor_region:
    polygon: [[17, 18], [53, 18], [53, 39], [17, 39]]
  floor_collision: true
  obstacles: []

task:
  polyline: [[45, 31.25, 1.2], [25, 31.25, 1.2], [25, 23.25, 1.2]]

encoder:
  plugin: octree
  params: {cell_size_m: 0.2}

capability:
  continuity_gain_rad_per_m: 4.0
  use_singularity_sign: true

optimizer:
  plugin: nelder_mead
  params: {n_starts: 2, initial_step: 0.5, xatol: 0.01}

planner:
  kind: dp
  first_states_m: [4.5, 4.0, 3.5, 3.0]   # the paper's section 4.1
  alpha_min_m: 3.5
  alpha_max_m: 4.5
  n_states: 4
  evaluations_per_state: 60
  screening_points: 24

output:
  figures: true
