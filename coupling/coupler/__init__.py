"""Layer 2: the coupler, which owns the order of one coupling interval (DESIGN 5)."""

from coupling.coupler.coupler import Coupler, Exchange, GrainSample, implicit_drag

__all__ = ["Coupler", "Exchange", "GrainSample", "implicit_drag"]
