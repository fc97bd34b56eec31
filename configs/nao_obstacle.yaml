name: nao_obstacle
experiment: nao_walk
seed: 0
nao_walk:
  data_dir: null
  n_traj_per_leg: 25
  points_per_phase: 20
  apex: [0.015, 0.045]
  dim: 4
  n_rbf: 20
  restarts: 8
  cv_dims: [1, 2, 3, 4, 5, 6]
  cv_folds: 3
  cv_penalty: 1.0       # CV rule: argmin log10(max(e(d), cv_floor)) + cv_penalty d (skillgeo.manifold.select.cv_dimension)
  cv_floor: 1.0e-6
  cv_skills: [swing_left]
  n_steps: 32
  step_length: [0.0, 0.12]
  n_swing: 16
  n_shift: 16
  min_apex: 0.015
  n_obstacle: 16
  obstacle_rounds: 1     # >1: further draws of n_obstacle steps until n_obstacle generate (refusals are counted)
  ball_radius: 0.015     # the former ball scene's (unused by the experiment)
  ball_margin: 0.01
  obstacle_kinds: [post] # skillgeo.robots.nao.leg_obstacles: a post beside the start foot; box: a low box ahead of the support foot
  post_radius: 0.004
  box_height: 0.025
  obstacle_gap: 0.006    # each this far from the swing's start and goal footprints
  obstacle_margin: 0.005 # task space (and the joint-space method's lift): every leg geom keeps this clearance
  joint_margin: 0.008    # joint-space points: poses whose leg geoms come within this of an obstacle
  task_iter: 400         # iterations of the task-space solves
  task_starts: 3         # the task-space method from the swing and 2 bent copies (the shortest deliverable kept)
  feedforward: true      # obstacle swings played with static feed-forward targets (skillgeo.robots.nao.feedforward)
  rows_per_segment: 5
  n_substeps: 10
  settle_steps: 250
  mjx_float32: false
  n_cpu_compare: 8
  n_baseline: 4
  render_frames: 5      # offscreen frames of a step past the obstacles (skipped without GL)
  figures: true
