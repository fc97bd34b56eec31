# Nao walking training data (paper section IV-A): `skillgeo run configs/nao_data.yaml`
name: nao_data
experiment: nao_data
seed: 0
nao_data:
  n_traj_per_leg: 50
  points_per_phase: 10
  step_length: [0.0, 0.12]     # m, forward
  step_width: [0.09, 0.105]    # m, lateral sole separation at start and goal
  apex: [0.015, 0.025]         # m, swing apex height
  solver: jax                  # jax (batched Gauss-Newton) or scipy (TRF, the paper's)
