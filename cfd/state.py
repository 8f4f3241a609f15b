"""State of the flow and the source fields that drive it.

The grid is staggered (a MAC grid, Harlow & Welch 1965), x periodic:

- ``U`` [m/s], shape (ny, nx): streamwise velocity on the x-faces; ``U[j, i]``
  sits at x = i dx (the left face of cell i), y = y_centres[j]. Periodicity
  makes the face of x = L_x the face of x = 0.
- ``V`` [m/s], shape (ny + 1, nx): bed-normal velocity on the y-faces;
  ``V[j, i]`` sits at x = x_centres[i], y = y_faces[j]; ``V[0] = V[ny] = 0``
  (bottom and rigid lid).
- ``k`` [m2/s2], ``eps`` [m2/s3], ``P`` [Pa], shape (ny, nx): turbulent
  kinetic energy, its dissipation rate and the pressure (deviation from
  hydrostatic, periodic in x) at the cell centres.

With nx = 1 the U column is the velocity of the 1DV model and V = 0.

Sources are cell fields, shape (ny, nx), all per unit *mixture* volume
(DESIGN section 3, volume-averaged form):

- ``F_x``, ``F_y`` [N/m3]: the explicit part of the force per unit volume
  exerted *on the fluid* by the particles of a cell; the momentum equations
  receive F/rho (not divided by the fluid fraction).
- ``K`` [kg m^-3 s^-1] and ``U_p``, ``V_p`` [m/s]: the semi-implicit part of
  that force, K (U_p - U) along x and K (V_p - V) along y, with K >= 0 the
  cell's drag coefficient and (U_p, V_p) the K-weighted velocity the drag
  pulls the fluid towards; -K U goes into the implicit operator.
- ``S_k`` [m2/s3]: particle source of turbulent kinetic energy,
  (<u f_dx> + <v f_dy>)/rho per unit mixture volume; it enters the k equation
  as S_k and the eps equation as (eps/k) S_k (DESIGN section 3).
- ``C`` [-]: solid volume fraction, in [0, MAX_SOLID_FRACTION]; the fluid
  fraction alpha = 1 - C multiplies the fluid's inertia, stresses and body
  force.
"""

from __future__ import annotations

from dataclasses import InitVar, dataclass

import numpy as np

from cfd import native
from cfd.grid import Grid

#: Random close packing of spheres, the one cap of the solid fraction C for the fluid and
#: for the drag law [-].
MAX_SOLID_FRACTION = 0.64

#: The fields of :class:`Sources`, in the order of its constructor.
SOURCE_FIELDS = ("F_x", "F_y", "S_k", "C", "K", "U_p", "V_p")
_C_ROW, _K_ROW = SOURCE_FIELDS.index("C"), SOURCE_FIELDS.index("K")


def _frozen_array(a, adopt: bool = False) -> np.ndarray:
    """A read-only, C-contiguous float array of the values of ``a``: a copy, or with ``adopt``
    ``a`` itself when it is such an array and owns its data."""
    if adopt and type(a) is np.ndarray and a.dtype == np.float64 and a.flags.owndata and a.flags.c_contiguous:
        a.setflags(write=False)
        return a
    a = np.array(a, dtype=float, copy=True)
    a.setflags(write=False)
    return a


def _finite(a: np.ndarray) -> bool:
    """True when every element of ``a`` is finite (one reduction; exact: the full
    check runs only when the sum is not finite, which an overflow alone can cause)."""
    return bool(np.isfinite(np.add.reduce(a, axis=None))) or bool(np.isfinite(a).all())


@dataclass(frozen=True, eq=False)
class FlowState:
    """Flow fields at one instant (see the module docstring for the layout).

    The arrays are read-only copies owned by the state; a solver step makes
    a new state, so a state held by the caller never goes stale or changes.
    With ``adopt`` the C-contiguous float arrays that own their data are taken without a
    copy (made read-only: for arrays made for the state, which the caller
    writes no more, and for those of an earlier state, which cannot change).

    Parameters
    ----------
    U : numpy.ndarray
        Streamwise velocity on the x-faces [m/s], shape (ny, nx).
    V : numpy.ndarray
        Bed-normal velocity on the y-faces [m/s], shape (ny + 1, nx).
    k : numpy.ndarray
        Turbulent kinetic energy at the cell centres [m2/s2], shape (ny, nx).
    eps : numpy.ndarray
        Dissipation rate of k at the cell centres [m2/s3], shape (ny, nx).
    P : numpy.ndarray
        Pressure, deviation from hydrostatic, at the cell centres [Pa],
        shape (ny, nx).
    time : float
        Simulated time [s].
    adopt : bool
        Take the C-contiguous float arrays that own their data without copying them
        (default False).
    """

    U: np.ndarray
    V: np.ndarray
    k: np.ndarray
    eps: np.ndarray
    P: np.ndarray
    time: float = 0.0
    adopt: InitVar[bool] = False

    def __post_init__(self, adopt: bool) -> None:
        names = ("U", "V", "k", "eps", "P")
        for name in names:
            object.__setattr__(self, name, _frozen_array(getattr(self, name), adopt))
        ny, nx = self.U.shape if self.U.ndim == 2 else (0, 0)
        expected = {"U": (ny, nx), "V": (ny + 1, nx), "k": (ny, nx), "eps": (ny, nx), "P": (ny, nx)}
        for name, shape in expected.items():
            a = getattr(self, name)
            if a.shape != shape or a.ndim != 2:
                raise ValueError(f"FlowState.{name} has shape {a.shape}: must be {shape}")
        if native.enabled and native.state_pass(self.U, self.V, self.k, self.eps, self.P):
            return  # the same checks in one compiled loop (`cfd.native`); numpy's say what fails
        for name in names:
            if not _finite(getattr(self, name)):
                raise ValueError(f"FlowState.{name} holds non-finite values: must be finite")
        if not (self.k.min() > 0.0 and self.eps.min() > 0.0):
            raise ValueError("FlowState.k and FlowState.eps must be > 0 everywhere")

    @property
    def shape(self) -> tuple[int, int]:
        """Cell shape (ny, nx) of the state."""
        return self.k.shape

    def to_dict(self) -> dict:
        """Copies of the fields and the time, for checkpoints."""
        return {"U": self.U.copy(), "V": self.V.copy(), "k": self.k.copy(),
                "eps": self.eps.copy(), "P": self.P.copy(), "time": float(self.time)}

    @classmethod
    def from_dict(cls, data: dict) -> "FlowState":
        """Inverse of :meth:`to_dict`."""
        return cls(U=data["U"], V=data["V"], k=data["k"], eps=data["eps"], P=data["P"],
                   time=float(data["time"]))


@dataclass(frozen=True, eq=False)
class Sources:
    """Particle source fields on the cells, shape (ny, nx) each (see the module docstring).

    Parameters
    ----------
    F_x, F_y : numpy.ndarray
        Explicit force per unit mixture volume exerted on the fluid by the particles [N/m3].
    S_k : numpy.ndarray
        Particle source of turbulent kinetic energy per unit mixture volume [m2/s3].
    C : numpy.ndarray
        Solid volume fraction [-], in [0, MAX_SOLID_FRACTION].
    K : numpy.ndarray, optional
        Drag coefficient of the cell [kg m^-3 s^-1], >= 0 (zeros by default).
    U_p, V_p : numpy.ndarray, optional
        K-weighted velocity the drag pulls the fluid towards [m/s] (zeros by default).
    """

    F_x: np.ndarray
    F_y: np.ndarray
    S_k: np.ndarray
    C: np.ndarray
    K: np.ndarray | None = None
    U_p: np.ndarray | None = None
    V_p: np.ndarray | None = None

    def __post_init__(self) -> None:
        # the fields are copied into one read-only block (7, ny, nx) and checked together: a
        # coupler builds new sources every interval, and seven copies and checks of small
        # arrays cost more than the block's one
        shape = np.shape(self.C)
        arrays = {}
        for name in SOURCE_FIELDS:
            value = getattr(self, name)
            if value is None:
                continue
            a = np.asarray(value, dtype=float)
            if a.ndim != 2 or a.shape != shape:
                raise ValueError(f"Sources.{name} has shape {a.shape}: must be 2-D and equal to C's {shape}")
            arrays[name] = a
        block = np.zeros((len(SOURCE_FIELDS),) + shape)
        for i, name in enumerate(SOURCE_FIELDS):
            if name in arrays:
                block[i] = arrays[name]
        self._install(block)

    @classmethod
    def from_block(cls, block: np.ndarray) -> "Sources":
        """Sources whose fields are the rows of ``block``, shape (7, ny, nx) in the order of
        ``SOURCE_FIELDS`` (F_x, F_y, S_k, C, K, U_p, V_p), checked as the constructor checks
        them. The block itself is kept (made read-only), not copied: for a caller that builds
        new sources every interval (the coupler) and fills one block instead of seven arrays."""
        block = np.asarray(block, dtype=float)
        if block.ndim != 3 or block.shape[0] != len(SOURCE_FIELDS):
            raise ValueError(f"a source block has shape {block.shape}: must be ({len(SOURCE_FIELDS)}, ny, nx)")
        sources = object.__new__(cls)
        sources._install(block)
        return sources

    def _install(self, block: np.ndarray) -> None:
        """Make the fields read-only views of the rows of ``block`` and check them."""
        block.setflags(write=False)
        # the fields, read-only views of the rows (set past the frozen dataclass's __setattr__,
        # as object.__setattr__ would, in one call: a coupler builds sources every interval)
        self.__dict__.update(zip(SOURCE_FIELDS, block))
        if native.enabled and block.flags.c_contiguous and native.sources_pass(block, _C_ROW, _K_ROW,
                                                                               MAX_SOLID_FRACTION):
            return  # the checks below, in one compiled loop; they say what fails
        if not _finite(block):
            name = next(name for name in SOURCE_FIELDS if not _finite(getattr(self, name)))
            raise ValueError(f"Sources.{name} holds non-finite values: must be finite")
        if not (self.C.min() >= 0.0 and self.C.max() <= MAX_SOLID_FRACTION):
            raise ValueError(f"Sources.C spans [{self.C.min()}, {self.C.max()}]: must lie in "
                             f"[0, {MAX_SOLID_FRACTION}] (random close packing)")
        if not self.K.min() >= 0.0:
            raise ValueError(f"Sources.K has a minimum of {self.K.min()}: must be >= 0 kg m^-3 s^-1")

    @classmethod
    def zeros(cls, grid: Grid) -> "Sources":
        """Sources of clear water (all fields zero) on ``grid``."""
        z = np.zeros((grid.ny, grid.nx))
        return cls(F_x=z, F_y=z, S_k=z, C=z)

    def to_dict(self) -> dict:
        """Copies of the fields, for checkpoints."""
        return {name: np.array(getattr(self, name)) for name in SOURCE_FIELDS}

    @classmethod
    def from_dict(cls, data: dict) -> "Sources":
        """Inverse of :meth:`to_dict` (fields missing from ``data`` are zero)."""
        return cls(**{name: np.array(data[name]) for name in SOURCE_FIELDS if name in data})


@dataclass(frozen=True, eq=False)
class AppliedExchange:
    """The particle force the fluid equations actually applied over one step.

    Parameters
    ----------
    force_x : numpy.ndarray
        Mean force per unit mixture volume on the fluid along x at the x-faces
        [N/m3], shape (ny, nx): F_x + K (U_p - U) with the U of the implicit
        operator, both at the faces.
    force_y : numpy.ndarray
        The same along y per cell [N/m3], shape (ny, nx): what the V equation
        applied at the interior y-faces, shared back half and half to the two
        cells of each face, plus the halves at the bottom and the lid, which
        the walls take up through the pressure (zero when nx = 1: the 1DV
        model has no V equation, its pressure is hydrostatic).
    U_drag, V_drag : numpy.ndarray
        The velocities the implicit drag term used [m/s], at the cell centres,
        shape (ny, nx): grains given the drag beta_i (U_drag - u~_i), with the
        weights of the projection, receive exactly minus ``force_x``.
    dt : float
        Length of the step [s].
    """

    force_x: np.ndarray
    force_y: np.ndarray
    U_drag: np.ndarray
    V_drag: np.ndarray
    dt: float

    def impulse(self, cell_volumes: np.ndarray) -> np.ndarray:
        """Total impulse (x, y) the fluid received over the step [N s] in cells of
        ``cell_volumes`` [m3], shape (ny, nx)."""
        return np.array([np.sum(self.force_x * cell_volumes),
                         np.sum(self.force_y * cell_volumes)]) * self.dt
