# The paper's Table 2 case (Graczykowski & Faraj 2020) with the values it leaves open
# (stroke 90 mm, Av_max 20 mm^2, control step 0.1 ms). Ideal sensors. SI units.
name: default
description: "Table 2: M = 5 kg, v0 = 5 m/s, 40 mm bore, p0 = 300 kPa, no disturbance, ideal sensors"
gas: {R: 287.69, kappa: 1.4}
rig:
  V01: 7.54e-6
  V02: 118.12e-6
  h01: 0.006
  h02: 0.094
  p01: 300000.0
  p02: 300000.0
  T01: 293.15
  T02: 293.15
  stroke: 0.090
impact: {mass: 5.0, velocity: 5.0, time: 0.0005}
disturbance: {stiffness: 0.0, damping: 0.0, friction: 0.0}
valve: {area_min: 0.0, area_max: 20.0e-6, actuator: {model: ideal}}
control: {step: 1.0e-4, substeps: 2, duration_max: 0.2, post_stop: 0.005, seed: 0}
passive: {area: 7.1e-6}
