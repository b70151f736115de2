# `realistic` with a controller that is not told the mass: it identifies the equivalent mass
# M_eq online from the first milliseconds of the response (pneumatic force against the measured
# acceleration, EPPC) and refines it as the impact goes on (docs/control.md).
base: realistic
name: realistic_unknown_mass
description: "realistic with controller.mass: unknown (M_eq identified online)"
controller: {mass: unknown}
