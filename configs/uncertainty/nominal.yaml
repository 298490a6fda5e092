# No uncertainty: exact sensing, exact probe placement and stopping, nominal parameters.
# With it an environment push equals meso_gym.physics.simulator.simulate_push exactly.
name: nominal
description: No error of any kind; the paper's nominal parameters.
worst_case: false
sensing:
  position_um: 0.0
  angle_deg: 0.0
actuation:
  position_um: 0.0
  stop_latency_frames: 0.0
nominal:
  mu: 0.33
  e_x: 160.89
  e_theta: 60.64
  beta_deg: 0.2
  d4: 600.0
bounds: {}
