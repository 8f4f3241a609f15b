"""Configuration of the fluid phase: flow conditions and k-epsilon constants.

Two frozen dataclasses, checked once at construction:

- :class:`KEpsilonConstants`, the constants of the standard k-epsilon model
  (Launder & Spalding 1974): C_mu = 0.09, C_1eps = 1.44, C_2eps = 1.92,
  C_3eps = 1.0 (buoyancy), sigma_k = 1.0, sigma_eps = 1.3, turbulent Schmidt
  number S_c = 1.0 of the particle concentration, von Karman constant
  kappa = 0.41.
- :class:`FlowConfig`, the open-channel flow: bed slope i_b = sin(theta),
  water depth h, equivalent bed roughness k_s, fluid density rho and kinematic
  viscosity nu, gravity g, the surface and bed conditions, and the density
  sigma of the sediment. sigma is kept here, not in the source fields, because
  the buoyant production of turbulence
  G = ((sigma - rho)/rho) g cos(theta) (nu_t/S_c) dC/dy needs it together with
  the concentration C (a source field) and the fluid density.

Variants are made with :func:`dataclasses.replace`, which validates again.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

SURFACE_CONDITIONS = ("damped", "symmetry")


class BedCondition(StrEnum):
    """The fluid's bottom boundary (DESIGN 3.1): a rough-wall function at y = 0 over the fixed
    bed, or a no-slip wall below an erodible deposit that the fluid domain reaches into."""

    ROUGH_WALL = "rough_wall"
    NO_SLIP = "no_slip"


BED_CONDITIONS = tuple(c.value for c in BedCondition)


def flow_condition_checks(slope, depth, roughness, density, viscosity, gravity, surface) -> list[tuple]:
    """The allowed ranges of the flow condition, one definition for ``FlowConfig`` and the
    ``[flow]`` table of a case: (name, value, ok, allowed) for each setting."""
    return [
        ("slope", slope, 0.0 < slope < 0.5, "in (0, 0.5)"),
        ("depth", depth, 0.002 <= depth <= 100.0, "in [0.002, 100] m"),
        ("roughness", roughness, 0.0 < roughness < depth, f"in (0, depth = {depth}) m"),
        ("density", density, 1.0 <= density <= 2.0e4, "in [1, 2e4] kg/m3"),
        ("viscosity", viscosity, 0.0 < viscosity <= 1.0, "in (0, 1] m2/s"),
        ("gravity", gravity, 0.1 <= gravity <= 100.0, "in [0.1, 100] m/s2"),
        ("surface", surface, surface in SURFACE_CONDITIONS, f"one of {SURFACE_CONDITIONS}"),
    ]


def _check(owner: str, checks: list[tuple[str, object, bool, str]]) -> None:
    for name, value, ok, allowed in checks:
        if not ok:
            raise ValueError(f"{owner}.{name} = {value!r} is not allowed: must be {allowed}")


@dataclass(frozen=True)
class KEpsilonConstants:
    """Constants of the standard k-epsilon model (Launder & Spalding 1974).

    Parameters
    ----------
    C_mu : float
        Eddy-viscosity constant, nu_t = C_mu k^2/eps.
    C1 : float
        Production coefficient C_1eps of the eps equation.
    C2 : float
        Destruction coefficient C_2eps of the eps equation (1.92; the
        reference paper swaps the labels C_2eps and C_3eps).
    C3 : float
        Buoyancy coefficient C_3eps of the eps equation.
    sigma_k : float
        Turbulent Prandtl number of k.
    sigma_eps : float
        Turbulent Prandtl number of eps.
    S_c : float
        Turbulent Schmidt number of the particle volume fraction C.
    kappa : float
        Von Karman constant.
    """

    C_mu: float = 0.09
    C1: float = 1.44
    C2: float = 1.92
    C3: float = 1.0
    sigma_k: float = 1.0
    sigma_eps: float = 1.3
    S_c: float = 1.0
    kappa: float = 0.41

    def __post_init__(self) -> None:
        _check(
            "KEpsilonConstants",
            [
                ("C_mu", self.C_mu, 0.0 < self.C_mu < 1.0, "in (0, 1)"),
                ("C1", self.C1, 0.0 < self.C1 < 5.0, "in (0, 5)"),
                ("C2", self.C2, self.C1 < self.C2 < 5.0, f"in (C1 = {self.C1}, 5)"),
                ("C3", self.C3, 0.0 <= self.C3 <= 5.0, "in [0, 5]"),
                ("sigma_k", self.sigma_k, 0.0 < self.sigma_k <= 10.0, "in (0, 10]"),
                ("sigma_eps", self.sigma_eps, 0.0 < self.sigma_eps <= 10.0, "in (0, 10]"),
                ("S_c", self.S_c, 0.0 < self.S_c <= 10.0, "in (0, 10]"),
                ("kappa", self.kappa, 0.1 <= self.kappa <= 1.0, "in [0.1, 1]"),
            ],
        )


@dataclass(frozen=True)
class FlowConfig:
    """Open-channel flow conditions of the fluid model.

    Parameters
    ----------
    slope : float
        Bed slope i_b = sin(theta) [-], in (0, 0.5).
    depth : float
        Water depth h [m], level of the rigid lid above the bed level y = 0;
        must equal the depth of the grid.
    roughness : float
        Equivalent sand roughness k_s of the rough-wall function [m].
    density : float
        Fluid density rho [kg/m3].
    viscosity : float
        Kinematic viscosity nu [m2/s].
    gravity : float
        Gravitational acceleration g [m/s2].
    surface : str
        ``"damped"`` (rigid lid with the free-surface damping of eps,
        Celik & Rodi 1984) or ``"symmetry"`` (plain symmetry, d eps/dy = 0).
    bed : str
        ``"rough_wall"`` (rough-wall function at y = 0; the grid must start at
        y_bottom = 0) or ``"no_slip"`` (no-slip wall at the bottom of a domain
        that may reach into an erodible deposit, y_bottom <= 0).
    sediment_density : float
        Density sigma of the particles whose volume fraction C is given in the
        sources [kg/m3]; enters the buoyant production G.
    constants : KEpsilonConstants
        Constants of the k-epsilon model.
    """

    slope: float
    depth: float
    roughness: float = 0.005
    density: float = 1000.0
    viscosity: float = 1.0e-6
    gravity: float = 9.81
    surface: str = "damped"
    bed: str = "rough_wall"
    sediment_density: float = 2600.0
    constants: KEpsilonConstants = field(default_factory=KEpsilonConstants)

    def __post_init__(self) -> None:
        _check(
            "FlowConfig",
            flow_condition_checks(self.slope, self.depth, self.roughness, self.density, self.viscosity,
                                  self.gravity, self.surface) + [
                ("bed", self.bed, self.bed in BED_CONDITIONS, f"one of {BED_CONDITIONS}"),
                ("sediment_density", self.sediment_density,
                 0.0 < self.sediment_density <= 2.5e4, "in (0, 2.5e4] kg/m3"),
                ("constants", self.constants, isinstance(self.constants, KEpsilonConstants),
                 "a KEpsilonConstants"),
            ],
        )
        object.__setattr__(self, "bed", BedCondition(self.bed))

    @property
    def cos_theta(self) -> float:
        """cos(theta) of the bed inclination [-]."""
        return math.sqrt(1.0 - self.slope**2)

    @property
    def shear_velocity(self) -> float:
        """Shear velocity of uniform clear-water flow u* = sqrt(g h i_b) [m/s]."""
        return math.sqrt(self.gravity * self.depth * self.slope)

    @property
    def relative_density(self) -> float:
        """Excess density ratio (sigma - rho)/rho of the sediment [-]."""
        return (self.sediment_density - self.density) / self.density
