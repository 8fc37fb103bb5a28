"""What every model offers the code that takes any of them: the Model protocol.

FlightModel (model.py), AveragedModel (averaging.py), FittedAveragedModel (fitted.py) and
CommandedModel (generator.py) are different physics behind one small surface: named layouts of
their state, input and parameter vectors, the nominal vectors, and the right-hand side
xdot = dynamics(x, u, p, t) as a CasADi Function. The scaling of the hover orbit (ocp.trim)
needs nothing more, so it takes any of the four.

ModelWithOutputs adds the named outputs y = y_function(x, u, p, t), which the integrators
(vifs_sym.integrators) sample along a run: all but the fitted model have them. More than this
is particular to a model and is asked of it by name where needed: the full `function` with
every named output, the controls of a wingbeat-rate model, the sensors.
"""

from __future__ import annotations

from typing import Protocol, runtime_checkable

import casadi as ca
import numpy as np

from .layout import Layout


@runtime_checkable
class Model(Protocol):
    """A continuous-time model xdot = dynamics(x, u, p, t) with named vectors.

    Attributes
    ----------
    state, input, param : Layout
        The names (and blocks) of the entries of x, u and p.
    x0, u0, p0 : numpy.ndarray
        The nominal state, input and parameter vectors (sizes nx, nu, param.size).
    drive : str
        A short name of what drives the model ("prescribed", "actuator", "averaged48",
        "commanded", ...); it names the compiled Functions built from the model.
    dynamics : casadi.Function
        (x, u, p, t) -> xdot, inputs named "x", "u", "p", "t" (an averaged model with located
        quadrature takes its rule after them), output "xdot".
    """

    state: Layout
    input: Layout
    param: Layout
    x0: np.ndarray
    u0: np.ndarray
    p0: np.ndarray
    drive: str
    dynamics: ca.Function

    @property
    def nx(self) -> int:
        """The number of states, state.size."""
        ...

    @property
    def nu(self) -> int:
        """The number of inputs, input.size."""
        ...


@runtime_checkable
class ModelWithOutputs(Model, Protocol):
    """A Model with named outputs: what the integrators take.

    Attributes
    ----------
    output : Layout
        The names (and blocks) of the entries of y.
    y_function : casadi.Function
        (x, u, p, t) -> y, inputs named as those of dynamics, output "y".
    """

    output: Layout
    y_function: ca.Function
