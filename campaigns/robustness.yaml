# The paper's robustness claim as a map: impacts the controller was not tuned for.
# M 2.5-7.5 kg x v0 3-6 m/s (21 x 16 points), each with no disturbance, the elastic k = 2000 N/m
# and the viscous c = 40 N s/m one, for every registered strategy but the NMPC reference, plus the
# tuned passive baseline: 21 x 16 x 3 x 10 = 10 080 runs. Ideal sensors (see noise_montecarlo.yaml for noise).
name: robustness
description: "M 2.5-7.5 kg x v0 3-6 m/s x {none, k 2000 N/m, c 40 N s/m}, every strategy and baseline"
base: default
axes:
  impact.mass: {linspace: [2.5, 7.5, 21]}
  impact.velocity: {linspace: [3.0, 6.0, 16]}
  disturbance.stiffness: [0.0, 2000.0, 0.0]
  disturbance.damping: [0.0, 0.0, 40.0]
zip:
  - [disturbance.stiffness, disturbance.damping]
strategies: all
