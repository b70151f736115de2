"""A user force law for the campaign tests' error rows (loaded through `disturbance.custom`)."""


def fails_above_4_mps(t: float, u: float, v: float) -> float:
    """Zero, but raises once the object moves faster than 4 m/s (a law with a limited domain)."""
    if v > 4.0:
        raise ValueError(f"force law defined for v <= 4 m/s, got v = {v:.3f} m/s")
    return 0.0


def kills_the_process_above_4_mps(t: float, u: float, v: float) -> float:
    """Zero, but ends the whole worker process once v > 4 m/s (a crashing extension module)."""
    if v > 4.0:
        import os

        os._exit(3)
    return 0.0
