# The noisy sensors of `noisy` on a rig with a fast piezo valve: first-order lag 0.5 ms and a
# dead time of 0.2 ms between the command and the orifice (the paper: practical IPC "requires the
# use of very fast actuators"). The controller is told the same actuator (controller.actuator
# defaults to valve.actuator; set its fields to mismatch it).
base: noisy
name: realistic
description: "noisy sensors + piezo valve: lag 0.5 ms, dead time 0.2 ms"
valve: {actuator: {model: lag, time_constant: 5.0e-4, dead_time: 2.0e-4}}
