"""A strategy of your own, in one file: registered under the name `koc_bang_bang` when the package is installed
(the `absorber_ros.controllers` entry point in pyproject.toml makes every absorber process import it)."""

from __future__ import annotations

from absorber_ros.control import register
from absorber_ros.control.blocks import GasState, extreme_area
from absorber_ros.control.strategies import IPCController, Plan


@register("koc_bang_bang")
class KocBangBang(IPCController):
    """The extreme opening of Eq. 47 every step: closed while the deceleration is below the KOC level, fully
    open above it. The IPC frame around it (state estimation, a_opt, the stop rule) is the paper's strategies'."""

    name = "koc_bang_bang"

    def correct(self, x: GasState, a_opt: float) -> Plan:
        """One step's plan: (openings over the step, stage, predicted end-of-step acceleration)."""
        a = extreme_area(self.cfg, x.a, a_opt)
        return (a,), "closed" if a <= self.cfg.area_min else "open", a_opt
