"""Layer 2: the coupler, which owns the order of one coupling interval (DESIGN 5).

``coupler``  ``Coupler``: the interval's physics, step by step (``Coupler.step``)
``grains``   the grain side: the sample, the implicit drag, the Verlet impulse, the non-drag
             force estimate, the grain count
``sources``  the fluid side: x-averaging, the running source average, the fluid's sources,
             the momentum exchanged
``fields``   the fluid fields at the cell centres, once per flow state
``budget``   the x-momentum budget of the fluid column
``ranks``    sums over the MPI ranks
``overlap``  the worker thread of ``run.overlap`` and the switch interval while it runs
``timing``   the wall time of each part of an interval
"""

from coupling.coupler.coupler import Coupler
from coupling.coupler.grains import GrainSample, implicit_drag
from coupling.coupler.sources import Exchange

__all__ = ["Coupler", "Exchange", "GrainSample", "implicit_drag"]
