"""The rig's physics, ROS-free: gas and valve functions, the full and simplified models, the plant."""

from .gas import GasConstants, orifice_flow, psi
from .model import FullModel, SimplifiedModel
from .plant import Plant, PlantState, SensorSample, StepResult, Truth, ValveCommand

__all__ = [
    "FullModel", "GasConstants", "Plant", "PlantState", "SensorSample", "SimplifiedModel", "StepResult",
    "Truth", "ValveCommand", "orifice_flow", "psi",
]
