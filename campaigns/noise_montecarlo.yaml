# Monte Carlo over sensor noise: the noisy scenario (noise, bias, quantisation, lag, 1-step latency
# on every channel) with 100 seeds at each point of a coarse 3 x 3 impact grid, for the four IPC
# strategies and the baselines: 3 x 3 x 5 x 100 = 4 500 runs. The report's p95 maps are the
# worst-case-but-one-in-twenty view.
name: noise_montecarlo
description: "noisy sensors x 100 seeds x M {3, 5, 7} kg x v0 {3.5, 5, 6} m/s"
base: noisy
axes:
  impact.mass: [3.0, 5.0, 7.0]
  impact.velocity: [3.5, 5.0, 6.0]
strategies: [two_stage, constant_valve, assumed_kinematics, aia, passive]
seeds: 100
