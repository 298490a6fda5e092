# The paper's uncertainty (Cheng et al., RSS 2007, section II-A).
# Loaded and validated by meso_gym.uncertainty.load_uncertainty_set("paper").
name: paper
description: >-
  Sensing within ±5 µm and ±0.3° (one camera pixel is 5.26 µm), probe placement
  within ±5 µm, the probe stops on the next 30 Hz camera frame, μ in the paper's
  fitted range [0.30, 0.36], e_x and e_θ within ±5 % of the fit, β in [0°, 0.4°].
worst_case: false        # true: every draw at a corner of its box
sensing:
  position_um: 5.0       # ± bound on the sensed x and y (µm)
  angle_deg: 0.3         # ± bound on the sensed θ (degrees)
actuation:
  position_um: 5.0       # ± bound on each probe's placement, x and y (µm)
  stop_latency_frames: 1.0  # the probe stops up to this many 30 Hz frames late
nominal:                 # ModelParams fields (beta in degrees); omitted: the model's default
  mu: 0.33
  e_x: 160.89
  e_theta: 60.64
  beta_deg: 0.2
  d4: 600.0
bounds:                  # [low, high] of each parameter drawn per episode; others exact
  mu: [0.30, 0.36]
  e_x: [152.8455, 168.9345]    # ±5 %
  e_theta: [57.608, 63.672]    # ±5 %
  beta_deg: [0.0, 0.4]
