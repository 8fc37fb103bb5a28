"""vifs-sym: the Virtual Insect Flight Simulator as CasADi symbolic models."""

from .layout import Layout
from .model import FlightModel
from .params import Insect, ParameterError, list_presets
from .protocol import Model, ModelWithOutputs

__all__ = ["FlightModel", "Insect", "Layout", "Model", "ModelWithOutputs", "ParameterError",
           "list_presets"]
__version__ = "0.1.0"
