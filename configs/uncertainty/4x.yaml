# The paper set with every half-width ×4 around the nominal (equals paper.scaled(4)).
name: 4x
description: Every bound of the paper set ×4 around the nominal.
worst_case: false
sensing:
  position_um: 20.0
  angle_deg: 1.2
actuation:
  position_um: 20.0
  stop_latency_frames: 4.0
nominal:
  mu: 0.33
  e_x: 160.89
  e_theta: 60.64
  beta_deg: 0.2
  d4: 600.0
bounds:
  mu: [0.21, 0.45]
  e_x: [128.712, 193.068]      # ±20 %
  e_theta: [48.512, 72.768]    # ±20 %
  beta_deg: [-0.6, 1.0]
