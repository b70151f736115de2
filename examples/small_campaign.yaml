# A campaign small enough to try in seconds: 3 masses x 2 velocities x 2 strategies = 12 runs of the
# default rig, at a coarse control step (0.5 ms) to keep it quick. Run it with
#   absorber sweep examples/small_campaign.yaml --out runs/small
name: small
description: "M {3, 5, 7} kg x v0 {4, 6} m/s, two strategies, coarse step"
base: default                      # a scenario name or file, as a scenario's own `base:`
set: {control.step: 5.0e-4}        # overrides for every run
axes:                              # any scenario key: a list, {linspace: [lo, hi, n]} or {logspace: [lo, hi, n]}
  impact.mass: [3.0, 5.0, 7.0]
  impact.velocity: [4.0, 6.0]
strategies: [assumed_kinematics, passive_tuned]   # registered controllers, `passive`, `passive_tuned`, or `all`
