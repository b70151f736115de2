# Default impact seen through realistic sensors (one step of latency on every channel).
#   pressure:     white noise 0.5 kPa (1 sigma), bias +0.3 kPa, 16 bit over 0-2 MPa (LSB 30.5 Pa)
#   temperature:  white noise 0.3 K, first-order lag 5 ms (thermocouple)
#   acceleration: white noise 2 m/s^2
#   displacement: white noise 20 um, 16 bit over the 90 mm stroke (LSB 1.37 um)
# Add `disturbance: {stiffness: 2000.0}` or `{damping: 40.0}` (or --set) for the disturbed cases.
base: default
name: noisy
description: "default with realistic sensors: noise, bias, quantisation, thermocouple lag, 1-step latency"
sensors:
  pressure: {noise: 500.0, bias: 300.0, bits: 16, range_min: 0.0, range_max: 2.0e6, latency: 1}
  temperature: {noise: 0.3, lag: 0.005, latency: 1}
  acceleration: {noise: 2.0, latency: 1}
  displacement: {noise: 20.0e-6, bits: 16, range_min: 0.0, range_max: 0.090, latency: 1}
control: {seed: 1}
