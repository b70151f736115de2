"""User force laws for the tests (loaded through `disturbance.custom`)."""


def constant_150N(t: float, u: float, v: float) -> float:
    return 150.0
