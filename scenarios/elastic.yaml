# Default impact with the paper's elastic disturbance F_dist = k u, k = 2000 N/m.
base: default
name: elastic
description: "default with an elastic disturbance k = 2000 N/m"
disturbance: {stiffness: 2000.0}
