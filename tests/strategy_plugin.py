"""A strategy added in one file outside `strategies.py` (imported by tests/test_control_registry.py,
and by node processes through ABSORBER_CONTROLLERS=strategy_plugin)."""

from __future__ import annotations

from absorber_ros.control import register
from absorber_ros.control.blocks import GasState, extreme_area
from absorber_ros.control.strategies import IPCController, Plan


@register("test_bang_bang")
class KocBangBang(IPCController):
    """The extreme opening of Eq. 47 every step: closed below the KOC level, open above it."""

    name = "test_bang_bang"

    def correct(self, x: GasState, a_opt: float) -> Plan:
        a = extreme_area(self.cfg, x.a, a_opt)
        return (a,), "closed" if a <= self.cfg.area_min else "open", a_opt
