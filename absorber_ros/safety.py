"""The rig's safe valve setting: where the watchdog puts the valve when its controller goes silent.

`controller.safe_area` when the scenario sets it; else the passive area tuned for the scenario's own
mass and velocity (`tuning.tune_passive`): the largest constant opening that still stops the object
within the stroke, so a stall at any point of the impact ends, at worst, like the best passive
absorber (peak about 2x the feasible optimum on the default impact, never bottomed).
"""

from __future__ import annotations

from functools import lru_cache

from .params import Scenario


@lru_cache(maxsize=32)
def _tuned(s: Scenario) -> float:
    from .tuning import tune_passive

    return float(tune_passive(s).area)


def safe_area_for(s: Scenario) -> float:
    """The watchdog's safe area for `s` (m²)."""
    if s.controller.safe_area is not None:
        return float(s.controller.safe_area)
    try:
        return _tuned(s)
    except TypeError:  # a scenario that cannot be hashed (a user force law object): tune without the cache
        from .tuning import tune_passive

        return float(tune_passive(s).area)
