# Default impact with the paper's viscous disturbance F_dist = c v, c = 40 N s/m.
base: default
name: viscous
description: "default with a viscous disturbance c = 40 N s/m"
disturbance: {damping: 40.0}
