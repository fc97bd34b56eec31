name: nao_obstacle
experiment: nao_walk
seed: 0
nao_walk:
  data_dir: null
  n_traj_per_leg: 25
  points_per_phase: 20
  apex:
  - 0.015
  - 0.045
  dim: 4
  n_rbf: 20
  restarts: 8
  cv_dims:
  - 1
  - 2
  - 3
  - 4
  - 5
  - 6
  cv_folds: 3
  cv_penalty: 1.0
  cv_floor: 1.0e-06
  cv_skills:
  - swing_left
  n_steps: 32
  step_length:
  - 0.0
  - 0.12
  n_swing: 16
  n_shift: 16
  min_apex: 0.015
  n_obstacle: 16
  obstacle_rounds: 1
  ball_radius: 0.015
  ball_margin: 0.01
  obstacle_kinds:
  - post
  post_radius: 0.004
  box_height: 0.025
  obstacle_gap: 0.006
  obstacle_margin: 0.005
  joint_margin: 0.008
  task_iter: 400
  task_starts: 3
  feedforward: true
  rows_per_segment: 5
  n_substeps: 10
  settle_steps: 250
  mjx_float32: false
  n_cpu_compare: 8
  n_baseline: 4
  render_frames: 5
  figures: true
