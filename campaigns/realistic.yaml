# The realistic rig (noisy sensors, valve lag 0.5 ms, dead time 0.2 ms) over the paper-style impact grid:
# mass 2.5-7.5 kg x velocity 3-6 m/s, the actuator-aware IPC strategies (the passive baseline bottoms in the heavy
# corner and would take the colour scale; see robustness.yaml for it).
# 5 x 4 x 4 = 80 runs.
name: realistic
description: "realistic rig (noisy sensors, valve lag 0.5 ms + dead time 0.2 ms), M 2.5-7.5 kg x v0 3-6 m/s"
base: realistic
axes:
  impact.mass: {linspace: [2.5, 7.5, 5]}
  impact.velocity: {linspace: [3.0, 6.0, 4]}
strategies: [assumed_kinematics, two_stage, constant_valve, constant_valve_alt]
