# The stretching policy and the oracle perception (cml.robot.manipulation.config). Lengths in metres on the table,
# uncertainties in m². How the values were chosen: docs/stretching.md ("Config choices").
policy:
  camera: top
  view_size_px: 400
  view_px_per_m: 340.0
  plane_z_m: 0.0021
  segment_threshold: 60.0
  min_area_m2: 0.01
  landmark_weights: [1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
  landmark_limit_m2: 4.0e-4
  class_limit: 0.5
  tolerance_m: 0.03
  place_tolerance_m: 0.02
  pull_m: 0.15
  min_pull_m: 0.01
  max_pull_m: 1.0
  lift_m: 0.08
  lift_per_m: 0.5
  stretch_lift_m: 0.02
  place_motion: arc
  edge_margin_m: 0.03
  grasp_inset_m: 0.01
  max_steps: 20
  stall_steps: 6
  progress_m: 0.005
  ordering: paper
  stretch: random
  robust_alignment: false
  skip_failed_placements: false
  recentre: false
  placement_gain: 0.3
  pair_placement: false
  pair_min_distance_m: 0.08
oracle:
  noise_m: 0.0
  dropout: 0.0
  category_error: 0.0
  visible_sigma_m: 0.005
  hidden_sigma_m: 0.08
  category_prob: 0.95
