"""Finite-volume grid of the vertically two-dimensional flow model.

x is streamwise, uniform and periodic with length ``length_x`` and ``nx`` cells
(``nx = 1`` gives the 1DV model of uniform flow). y is bed-normal, from the
bottom of the fluid domain ``y_bottom`` (0 for a fixed rough bed, negative
when the domain reaches into an erodible deposit) to the rigid lid at
``depth``. Cells may be stretched toward the bottom: cell heights grow
geometrically upward with ratio ``stretching`` (1 = uniform).

Arrays on cells have shape ``(ny, nx)``, index ``[j, i]`` with j along y.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import numpy as np


@dataclass(frozen=True)
class Grid:
    """Cell geometry of the fluid domain.

    Parameters
    ----------
    length_x : float
        Streamwise period L_x [m].
    nx : int
        Number of cells along x (>= 1).
    depth : float
        Water depth h, level of the rigid lid above the bed level y = 0 [m].
    ny : int
        Number of cells along y (>= 4).
    stretching : float
        Ratio of the heights of two neighbouring cells, upper over lower
        (1 <= stretching <= 1.2).
    y_bottom : float
        Level of the bottom boundary [m]; 0 on a fixed bed, negative when the
        fluid domain reaches down into an erodible deposit.
    """

    length_x: float
    nx: int
    depth: float
    ny: int
    stretching: float = 1.0
    y_bottom: float = 0.0

    def __post_init__(self) -> None:
        checks = [
            ("length_x", self.length_x > 0, "> 0 m"),
            ("nx", isinstance(self.nx, (int, np.integer)) and self.nx >= 1, "an integer >= 1"),
            ("depth", self.depth > 0, "> 0 m"),
            ("ny", isinstance(self.ny, (int, np.integer)) and self.ny >= 4, "an integer >= 4"),
            ("stretching", 1.0 <= self.stretching <= 1.2, "in [1, 1.2]"),
            ("y_bottom", self.y_bottom <= 0.0 and self.y_bottom > -self.depth, "in (-depth, 0] m"),
        ]
        for name, ok, allowed in checks:
            if not ok:
                raise ValueError(f"grid.{name} = {getattr(self, name)!r} is not allowed: must be {allowed}")

    @cached_property
    def dx(self) -> float:
        """Cell length along x [m]."""
        return self.length_x / self.nx

    @cached_property
    def x_faces(self) -> np.ndarray:
        """x of the nx + 1 cell faces [m], from 0 to length_x."""
        return np.linspace(0.0, self.length_x, self.nx + 1)

    @cached_property
    def x_centres(self) -> np.ndarray:
        """x of the nx cell centres [m]."""
        return (np.arange(self.nx) + 0.5) * self.dx

    @cached_property
    def y_faces(self) -> np.ndarray:
        """y of the ny + 1 cell faces [m], from y_bottom to depth."""
        r = self.stretching
        heights = r ** np.arange(self.ny)
        faces = np.concatenate([[0.0], np.cumsum(heights)])
        faces = self.y_bottom + (self.depth - self.y_bottom) * faces / faces[-1]
        faces[-1] = self.depth
        return faces

    @cached_property
    def dy(self) -> np.ndarray:
        """Cell heights [m], shape (ny,)."""
        return np.diff(self.y_faces)

    @cached_property
    def y_centres(self) -> np.ndarray:
        """y of the ny cell centres [m]."""
        return 0.5 * (self.y_faces[1:] + self.y_faces[:-1])

    @cached_property
    def centre_spacing(self) -> np.ndarray:
        """Distances between neighbouring cell centres [m], shape (ny - 1, 1), read-only."""
        spacing = np.diff(self.y_centres)[:, None]
        spacing.setflags(write=False)
        return spacing

    @cached_property
    def area(self) -> np.ndarray:
        """Cell areas in the x-y plane dx * dy [m^2], shape (ny, nx)."""
        return np.outer(self.dy, np.full(self.nx, self.dx))

    def volumes(self, width: float) -> np.ndarray:
        """Cell volumes for a slab of spanwise width ``width`` [m^3], shape (ny, nx)."""
        return self.area * width


def stretching_for_first_centre(depth: float, ny: int, first_centre: float,
                                y_bottom: float = 0.0) -> float:
    """Stretching ratio that puts the first cell centre at ``first_centre`` above ``y_bottom``.

    Parameters
    ----------
    depth : float
        Level of the lid [m].
    ny : int
        Number of cells along y.
    first_centre : float
        Wanted height of the first cell centre above the bottom [m]; at most
        half the uniform cell height (depth - y_bottom)/(2 ny), since cells
        can only grow upward.
    y_bottom : float
        Level of the bottom boundary [m].

    Returns
    -------
    float
        Ratio r in [1, 1.2] for :class:`Grid`.
    """
    height = depth - y_bottom
    first = 2.0 * first_centre
    uniform = height / ny

    def first_height(r: float) -> float:
        return height * (r - 1.0) / (r**ny - 1.0) if r > 1.0 else uniform

    if not 0.0 < first <= uniform * (1 + 1e-12):
        raise ValueError(f"first_centre = {first_centre!r} is not allowed: must be in (0, "
                         f"{0.5 * uniform!r}] m for ny = {ny} (half the uniform cell height)")
    if first_height(1.2) > first:
        raise ValueError(f"first_centre = {first_centre!r} is not allowed: needs a stretching "
                         f"above 1.2 for ny = {ny}; must be >= {0.5 * first_height(1.2)!r} m")
    lo, hi = 1.0, 1.2
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if first_height(mid) > first:
            lo = mid
        else:
            hi = mid
    return 0.5 * (lo + hi)
