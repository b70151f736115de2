# A scenario of your own: a heavier, slower impact on the default rig, seen through the `noisy` sensors,
# with a little Coulomb friction and a valve that lags. Run it with
#   absorber sim --scenario examples/my_scenario.yaml
# Every value is SI; every key, with its unit, default and allowed range, is in the guide's parameter
# reference (docs/reference/parameters.md). A key not named here keeps the base's value.
base: noisy                      # start from a shipped scenario (or a path to another file) and change what follows
name: my_scenario                # shown in summaries, run folders and reports
description: "7 kg at 4 m/s with Coulomb friction and a lagging valve, noisy sensors"

impact:
  mass: 7.0                      # kg, object plus piston (M)
  velocity: 4.0                  # m/s at contact (v0)
disturbance:                     # forces the controller does not model: F = k u + c v + friction
  friction: 20.0                 # N, Coulomb friction magnitude
valve:
  area_max: 2.0e-5               # m^2, largest effective opening (20 mm^2)
  actuator:                      # command -> orifice: ideal, a first-order `lag`, or a `rate` limit
    model: lag
    time_constant: 2.0e-4        # s
    dead_time: 0.0               # s, pure delay
control:
  step: 1.0e-4                   # s, control period (10 kHz)
  seed: 3                        # seeds the sensors' noise: same seed, same run, bit for bit
controller:
  strategy: assumed_kinematics   # used when the command line names none
  # mass: unknown                # let the controller identify the mass online instead of being told it
