# The three-link arm experiment (paper section III): `skillgeo run configs/arm3.yaml`
name: arm3
experiment: arm3
seed: 0
arm3:
  link_lengths: [0.3333333333333333, 0.3333333333333333, 0.3333333333333333]
  weights: [4.0, 2.0, 1.0]     # redundancy resolution min ||w * q||^2 s.t. fk(q) = x
  n_train: 100                 # samples the manifold is learnt from
  n_dense: 900                 # reference surface only (plots, no learning)
  dim: 2
  n_rbf: 10                    # the paper's setting
  width_scale: 2.0
  restarts: 8
  cross_validate: true         # also fit the (n_rbf, width) chosen by 4-fold CV
  cv_n_rbf: [5, 10, 20, 30]
  cv_width_scale: [1.0, 2.0, 3.0]
  n_geodesics: 20
  n_points: 32
  n_constrained: 8
  disc_radius: 0.02            # task-space no-go disc across the unconstrained path
  disc_path_frac: 1.0          # ... at most this fraction of the path's task-space length
  disc_offset: 0.0             # centre on the path (0) or off it by up to this x radius
  n_obstacle_points: 40
  clearance_extent_frac: 0.0   # required clearance = max(2 ell, this x the patch extent); 0: the paper's 2 ell
