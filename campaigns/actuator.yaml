# How fast must the valve be? (the paper assumes an ideal one). A first-order valve lag from
# 50 us to 5 ms times a pure dead time of 0 to 1 ms (0-10 control steps) on the default impact:
# 9 x 6 x 4 = 216 runs.
name: actuator
description: "valve time constant 50 us - 5 ms x dead time 0 - 1 ms, default impact"
base: default
set:
  valve.actuator.model: lag
axes:
  valve.actuator.time_constant: {logspace: [5.0e-5, 5.0e-3, 9]}
  valve.actuator.dead_time: [0.0, 1.0e-4, 2.0e-4, 3.0e-4, 5.0e-4, 1.0e-3]
strategies: [two_stage, constant_valve, assumed_kinematics, aia]
