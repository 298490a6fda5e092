# The paper set with every half-width doubled around the nominal (equals paper.scaled(2)).
name: 2x
description: Every bound of the paper set ×2 around the nominal.
worst_case: false
sensing:
  position_um: 10.0
  angle_deg: 0.6
actuation:
  position_um: 10.0
  stop_latency_frames: 2.0
nominal:
  mu: 0.33
  e_x: 160.89
  e_theta: 60.64
  beta_deg: 0.2
  d4: 600.0
bounds:
  mu: [0.27, 0.39]
  e_x: [144.801, 176.979]      # ±10 %
  e_theta: [54.576, 66.704]    # ±10 %
  beta_deg: [-0.2, 0.6]
