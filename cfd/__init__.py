"""Fluid phase of bedload: a vertically two-dimensional k-epsilon RANS model of open-channel flow.

Knows nothing about particles: it takes source fields (:class:`cfd.state.Sources`)
and returns a flow (:class:`cfd.state.FlowState`). Modules: grid, config,
state, kepsilon (closure kernels), boundary (wall and surface conditions),
operators and linalg (discretisation), solver (:class:`cfd.solver.FlowModel`),
diagnostics, clearwater.
"""

from cfd.config import FlowConfig, KEpsilonConstants
from cfd.grid import Grid
from cfd.solver import FlowModel, initial_state
from cfd.state import FlowState, Sources

__all__ = ["FlowConfig", "FlowModel", "FlowState", "Grid", "KEpsilonConstants", "Sources", "initial_state"]
