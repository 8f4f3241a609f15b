"""Transient and steady solver of the vertically two-dimensional k-epsilon flow.

Equations (DESIGN section 3; Launder & Spalding 1974), the volume-averaged form
with the fluid fraction alpha = 1 - C (C of the sources, frozen over a step),
Gamma = nu + nu_t, forces per unit mixture volume:

    dU/dx + dV/dy = 0
    alpha DU/Dt = alpha g sin(theta) - alpha (1/rho) dP/dx + d/dx(2 alpha Gamma dU/dx)
                  + d/dy(alpha Gamma (dU/dy + dV/dx)) + F_x/rho + K (U_p - U)/rho
    alpha DV/Dt = -alpha (1/rho) dP/dy + d/dx(alpha Gamma (dU/dy + dV/dx)) + d/dy(2 alpha Gamma dV/dy)
                  + F_y/rho + K (V_p - V)/rho

(nx = 1: alpha dU/dt = alpha g sin(theta) + d/dy(alpha Gamma dU/dy) + F_x/rho + K (U_p - U)/rho),
and the k and eps equations of :mod:`cfd.kepsilon` in the same form,

    alpha dk/dt   = d/dy(alpha (nu + nu_t/sigma_k) dk/dy) + alpha (P_k + G - eps) + S_k
    alpha deps/dt = d/dy(alpha (nu + nu_t/sigma_eps) deps/dy)
                    + alpha (eps/k)(C_1eps P_k + C_3eps G - C_2eps eps) + (eps/k) S_k,

with the wall and surface conditions of :mod:`cfd.boundary` (the wall flux
times the fluid fraction of the wall cell); x is periodic. The particle force
is not divided by alpha; with C = 0 and K = 0 every term is that of clear
water, bit for bit (every alpha is 1.0, every K term adds 0.0). The drag
K (U_p - U) is implicit in U (Sources: K >= 0, the cell's drag coefficient),
so that K dt/(rho alpha) >> 1 inside a deposit is stable; the force the
equations applied is returned by :meth:`FlowModel.advance_with_exchange`.
With nx > 1 the projection keeps div(u) = 0 (not div(alpha u) = 0, which
needs a variable-coefficient Poisson solver): exact for layers whose alpha
does not vary along x, as with ``coupling.x_average_sources``.

One step of length dt (finite volumes on the staggered grid of
:mod:`cfd.state`):

1. U* and V*: diffusion along y implicit (one tridiagonal system per column,
   the wall stress linearised as c U_1 with c from the old velocity; the
   diffusivity of U at the y-faces is the logarithmic mean of the cells',
   exact for nu_t linear in y, see :func:`cfd.operators.log_mean`);
   advection (first-order upwind), diffusion along x, the cross-derivative
   stresses, the old pressure gradient and the sources explicit.
2. Incremental projection (Chorin 1968; van Kan 1986): solve
   lap(phi) = div(u*)/dt directly (FFT along x, see :mod:`cfd.linalg`), then
   u = u* - dt grad(phi), P += rho phi. The new velocity is divergence-free
   to round-off; at a steady state phi = 0, so the steady solution is that of
   the discrete steady equations whatever dt.
3. k and eps with the new velocity and the old nu_t: diffusion along y
   implicit (the eps gradient at the y-faces from a power-law reconstruction,
   exact for eps ~ 1/y, see :func:`cfd.operators.power_law_gradient_weight`,
   times nu_t interpolated linearly to the face, so that the eps flux is exact
   in a log layer on any grid),
   P_k from the shear rate at the cell centre of the momentum equation's
   stresses (exact for the linear stress of uniform flow, so P_k = eps at
   the centre in a log layer, see :func:`cfd.kepsilon.strain_rate_squared`),
   the eps sources taken as cell means, the centre values times the cell
   mean of 1/y^2 over its centre value (exact in a log layer, where they go
   as 1/y^2, and consistent with the exact diffusion fluxes, which give the
   cell mean of the diffusion term; see
   :func:`cfd.operators.inverse_square_cell_mean_ratio`),
   the sources split positively (implicit sinks), k_1 and eps_1 of
   the wall function imposed in the first cell, eps_surf (damped lid) at the
   lid face; floors keep k and eps positive and the turbulence length scale
   C_mu^(3/4) k^(3/2)/eps below kappa times the depth of the domain.

With nx = 1 every x-difference vanishes, V = 0 and P = 0 are kept exactly and
steps 1-3 are those of the 1DV model of uniform flow; with nx > 1 and
x-uniform sources the columns stay identical to the 1DV one.

Explicit terms bound dt when nx > 1 (see :meth:`FlowModel.stable_time_step`);
the 1DV model is unconditionally stable in practice.
"""

from __future__ import annotations

import logging
import math

import numpy as np

from cfd import boundary, native
from cfd.config import BedCondition, FlowConfig
from cfd.grid import Grid
from cfd.kepsilon import (EPS_FLOOR, K_FLOOR, buoyant_production, concentration_gradient_coefficients, eddy_viscosity,
                          shear_production, turbulence_source_split)
from cfd.linalg import PoissonSolver, solve_tridiagonal
from cfd.operators import (centre_spacing, divergence, inverse_square_cell_mean_ratio,
                           log_mean_interior_y_faces, power_law_gradient_weight, shift_x, to_interior_y_faces, to_x_faces,
                           upwind_advection_cells, upwind_advection_u, upwind_advection_v)
from cfd.state import AppliedExchange, FlowState, Sources

logger = logging.getLogger(__name__)



def initial_state(grid: Grid, config: FlowConfig) -> FlowState:
    """A first guess of uniform flow: log-law U, Nezu & Nakagawa (1993) k and eps.

    U = (u*/kappa) ln(30 y/k_s) (at least 0.5 u*), k = 4.78 u*^2 exp(-2 y/h),
    eps = 9.8 (u*^3/h) (y/h)^(-1/2) exp(-3 y/h), with u* = sqrt(g h i_b),
    y the height above the bottom of the domain and h its depth.
    """
    h = grid.depth - grid.y_bottom
    u_star = math.sqrt(config.gravity * config.depth * config.slope)
    y = (grid.y_centres - grid.y_bottom)[:, None] * np.ones((1, grid.nx))
    kappa = config.constants.kappa
    U = np.maximum(u_star / kappa * np.log(30.0 * y / config.roughness), 0.5 * u_star)
    k = 4.78 * u_star**2 * np.exp(-2.0 * y / h)
    eps = 9.8 * u_star**3 / h * np.sqrt(h / y) * np.exp(-3.0 * y / h)
    return FlowState(U=U, V=np.zeros((grid.ny + 1, grid.nx)), k=k, eps=eps,
                     P=np.zeros((grid.ny, grid.nx)), time=0.0)


class StepInProgress:
    """A step of :meth:`FlowModel.begin_step` whose k and eps are still to be advanced.

    Attributes
    ----------
    exchange : AppliedExchange
        The particle force the momentum equation applied over the step and the velocity its
        implicit drag term used (final: step 3 does not change it).
    """

    def __init__(self, model: "FlowModel", exchange: AppliedExchange, parts: tuple):
        self.exchange = exchange
        self._model = model
        self._parts = parts
        self.state: FlowState | None = None

    def complete(self, turbulence_source: np.ndarray | None = None) -> FlowState:
        """Advance k and eps and install the new state of the model (once); returns it.

        ``turbulence_source``: the particle source S_k [m2/s3], shape (ny, nx), of the step
        when it was not known at ``begin_step`` (the sources given there then hold any S_k,
        unused: k and eps are the only equations it enters); None takes theirs.
        """
        if self.state is None:
            dt, sources, *rest = self._parts
            if turbulence_source is None:
                S_k = sources.S_k  # checked by Sources
            else:
                S_k = np.asarray(turbulence_source, dtype=float)
                if S_k.shape != sources.C.shape or not np.all(np.isfinite(S_k)):
                    raise ValueError(f"turbulence_source must be finite, of shape {sources.C.shape}")
            self.state = self._model._complete_step(dt, sources.C, S_k, *rest, self.exchange)
            self._parts = None
        return self.state


class FlowModel:
    """The fluid model: a grid, a configuration and the current flow state.

    Parameters
    ----------
    grid : Grid
        Grid; ``grid.depth`` must equal ``config.depth``. A rough-wall bed
        needs ``grid.y_bottom == 0`` and a first cell centre above k_s/30.
    config : FlowConfig
        Flow conditions.
    state : FlowState, optional
        Initial state; :func:`initial_state` by default.
    """

    def __init__(self, grid: Grid, config: FlowConfig, state: FlowState | None = None) -> None:
        if not math.isclose(grid.depth, config.depth, rel_tol=1e-12):
            raise ValueError(f"grid.depth = {grid.depth!r} must equal config.depth = {config.depth!r}")
        y1 = grid.y_centres[0] - grid.y_bottom
        if config.bed is BedCondition.ROUGH_WALL:
            if grid.y_bottom != 0.0:
                raise ValueError(f"grid.y_bottom = {grid.y_bottom!r} is not allowed with "
                                 "config.bed = 'rough_wall': must be 0")
            if y1 <= config.roughness / 30.0:
                raise ValueError(f"first cell centre y_1 = {y1!r} m is not allowed: must be above "
                                 f"k_s/30 = {config.roughness / 30.0!r} m (use fewer cells or less stretching)")
        self.grid = grid
        self.config = config
        self._y1 = float(y1)
        self._dy = grid.dy[:, None]
        self._dyc = centre_spacing(grid)
        self._heights = (grid.y_centres - grid.y_bottom)[:, None]
        self._face_heights = (grid.y_faces[1:-1] - grid.y_bottom)[:, None]
        # weight of the upper cell in the linear interpolation of a cell field to the face
        self._face_weight = (self._face_heights - self._heights[:-1]) / self._dyc
        # cell mean over centre value of the eps sources (1 in the wall cell, which is Dirichlet)
        wall_heights = (grid.y_faces - grid.y_bottom)[:, None]
        self._eps_source_weight = np.ones((grid.ny, 1))
        self._eps_source_weight[1:] = inverse_square_cell_mean_ratio(wall_heights[1:-1], wall_heights[2:])
        self._two_d = grid.nx > 1
        self._poisson = PoissonSolver(grid) if self._two_d else None
        self._in_progress: StepInProgress | None = None
        self._native_constants: tuple[np.ndarray, np.ndarray] | None = None  # of the compiled 1DV step
        # of the current state (the same numbers whoever asks: computed once per state)
        self._state_nu_t: tuple[FlowState, np.ndarray] | None = None
        self._state_u_star: tuple[FlowState, np.ndarray] | None = None
        self._state_momentum: tuple[FlowState, np.ndarray, np.ndarray, np.ndarray] | None = None
        h_domain = grid.depth - grid.y_bottom
        self._length_max = config.constants.kappa * h_domain
        self._time_scale = config.depth / config.shear_velocity
        self._state = initial_state(grid, config)
        if state is not None:
            self.set_state(state)

    # ------------------------------------------------------------------ state
    @property
    def state(self) -> FlowState:
        """The current flow state (immutable; replaced, not changed, by a step)."""
        return self._state

    def set_state(self, state: FlowState) -> None:
        """Replace the current state by ``state`` (shapes must match the grid)."""
        if state.shape != (self.grid.ny, self.grid.nx):
            raise ValueError(f"state has cell shape {state.shape}: must be "
                             f"{(self.grid.ny, self.grid.nx)} of the grid")
        self._state = state

    def state_dict(self) -> dict:
        """Copies of the state fields and time, for a checkpoint (plain data: float arrays
        ``U``, ``V``, ``k``, ``eps``, ``P`` and the float ``time``)."""
        return self._state.to_dict()

    def load_state_dict(self, data: dict) -> None:
        """Restore a state saved with :meth:`state_dict`."""
        self.set_state(FlowState.from_dict(data))

    # ------------------------------------------------------------ wall terms
    def wall_shear_velocity(self, U1: np.ndarray) -> np.ndarray:
        """Signed shear velocity of the bed wall function for first-cell velocities ``U1`` [m/s]."""
        cfg = self.config
        if cfg.bed is BedCondition.ROUGH_WALL:
            return boundary.rough_wall_shear_velocity(U1, self._y1, cfg.roughness, cfg.constants.kappa)
        return boundary.smooth_wall_shear_velocity(U1, self._y1, cfg.viscosity, cfg.constants.kappa)

    def eddy_viscosity(self) -> np.ndarray:
        """nu_t of the current state at the cells [m2/s] (read-only; computed once per state)."""
        s = self._state
        if self._state_nu_t is None or self._state_nu_t[0] is not s:
            nu_t = eddy_viscosity(s.k, s.eps, self.config.constants)
            nu_t.setflags(write=False)
            self._state_nu_t = (s, nu_t)
        return self._state_nu_t[1]

    def momentum_terms(self) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The terms of the next momentum step that depend on the current state alone: the
        diffusivity Gamma = nu + nu_t at the cells, its log mean at the interior y-faces of the
        x-faces, (ny - 1, nx), and the wall drag coefficient of the first cell (read-only;
        computed once per state, so
        that a caller can have them ready before :meth:`begin_step` needs them, as the
        coupler does beside the DEM)."""
        s = self._state
        if self._state_momentum is None or self._state_momentum[0] is not s:
            if native.enabled and not self._two_d:  # the same loop compiled (`cfd.native`)
                gamma, gamma_corner, c_wall = native.momentum_terms_1dv(self.config.viscosity, self.eddy_viscosity(),
                                                                        s.U[0], self.bed_shear_velocity())
            else:
                gamma = self.config.viscosity + self.eddy_viscosity()
                gamma_corner = log_mean_interior_y_faces(to_x_faces(gamma))
                c_wall = boundary.wall_drag_coefficient(s.U[0], self.bed_shear_velocity())
            for a in (gamma, gamma_corner, c_wall):
                a.setflags(write=False)
            self._state_momentum = (s, gamma, gamma_corner, c_wall)
        return self._state_momentum[1:]

    def bed_shear_velocity(self) -> np.ndarray:
        """The wall function's u* of the current state's first-cell velocity ``state.U[0]``
        [m/s]: ``wall_shear_velocity(state.U[0])``, computed once per state (the step that
        made the state computed it from the same numbers: kept with the state; read it, do
        not write it)."""
        s = self._state
        if self._state_u_star is None or self._state_u_star[0] is not s:
            self._state_u_star = (s, self.wall_shear_velocity(s.U[0]))
        return self._state_u_star[1]

    def stable_time_step(self, cfl: float = 0.5) -> float:
        """Largest dt for the explicit terms of the current state [s] (inf when nx = 1)."""
        if not self._two_d:
            return math.inf
        s = self._state
        gamma = self.config.viscosity + float(np.max(self.eddy_viscosity()))
        rate = (float(np.max(np.abs(s.U))) / self.grid.dx
                + float(np.max(np.abs(s.V))) / float(np.min(self.grid.dy))
                + 4.0 * gamma / self.grid.dx**2)
        return cfl / rate

    # ------------------------------------------------------------------ step
    def advance(self, dt: float, sources: Sources | None = None) -> FlowState:
        """Advance the flow by one step of ``dt`` [s] under ``sources`` (clear water if None).

        Returns the new state, which is also ``self.state``; the particle force
        the step applied is :attr:`applied_exchange` (see :meth:`advance_with_exchange`).
        """
        return self.advance_with_exchange(dt, sources)[0]

    def advance_with_exchange(self, dt: float, sources: Sources | None = None
                              ) -> tuple[FlowState, AppliedExchange]:
        """Advance the flow by one step of ``dt`` [s]; the new state and the particle force applied.

        The volume-averaged equations (module docstring) with the fluid
        fraction alpha = 1 - C of ``sources`` frozen over the step. The drag
        K (U_p - U) is implicit in U (and in V when nx > 1): the returned
        :class:`~cfd.state.AppliedExchange` holds the force the equations
        applied, from their own terms, and the velocity the implicit term used.
        With nx = 1 the bed-normal force is balanced by the (hydrostatic)
        pressure and does not enter; with nx > 1 a dt above
        :meth:`stable_time_step` is logged as a warning (the explicit terms may
        then blow up).
        """
        step = self.begin_step(dt, sources)
        return step.complete(), step.exchange

    def begin_step(self, dt: float, sources: Sources | None = None) -> "StepInProgress":
        """Steps 1-2 of a step of ``dt`` [s] (momentum and projection); step 3 (k and eps),
        which needs the new velocity but nothing of it is needed before the next step, is
        left to :meth:`StepInProgress.complete`.

        ``advance_with_exchange(dt, sources)`` is ``begin_step(dt, sources)`` then
        ``complete()``, operation for operation; in between, :attr:`state` is still the old
        state and ``StepInProgress.exchange`` the force the momentum equation applied.
        Complete a step before beginning the next one.
        """
        if self._in_progress is not None:
            raise RuntimeError("the last step of this flow model was begun but not completed")
        if not dt > 0.0:
            raise ValueError(f"dt = {dt!r} is not allowed: must be > 0 s")
        grid, cfg = self.grid, self.config
        if sources is None:
            sources = Sources.zeros(grid)
        elif sources.C.shape != (grid.ny, grid.nx):
            raise ValueError(f"sources have shape {sources.C.shape}: must be {(grid.ny, grid.nx)}")
        if self._two_d and dt > self.stable_time_step(1.0):
            logger.warning("dt = %.3g s exceeds the explicit limit %.3g s", dt, self.stable_time_step(1.0))
        s = self._state
        rho = cfg.density
        dy, dyc, dx = self._dy, self._dyc, grid.dx
        ny = grid.ny

        nu_t = self.eddy_viscosity()
        gamma, gamma_corner, c_wall = self.momentum_terms()
        if native.enabled and not self._two_d:  # the same loop compiled (`cfd.native`)
            return self._begin_compiled_step(dt, sources, nu_t, gamma_corner, c_wall)
        fraction = 1.0 - sources.C                      # alpha at the cells
        fraction_u = to_x_faces(fraction)               # alpha at the x-faces
        fraction_corner = to_interior_y_faces(fraction_u)
        f_x = sources.F_x / rho
        drag_u = to_x_faces(sources.K) / rho            # K/rho at the x-faces [1/s]
        pull_u = to_x_faces(sources.K * sources.U_p) / rho

        # 1. momentum predictor: alpha dU/dt = alpha g sin(theta) + d/dy(alpha Gamma dU/dy) + F/rho + K (U_p - U)/rho
        explicit_u = fraction_u * (cfg.gravity * cfg.slope) + to_x_faces(f_x) + pull_u
        if self._two_d:
            V_in = s.V[1:-1]
            dvdx = (V_in - shift_x(V_in, -1)) / dx  # interior corners
            tau_xx = 2.0 * fraction * gamma * (shift_x(s.U, 1) - s.U) / dx
            flux = np.zeros((ny + 1, grid.nx))
            flux[1:-1] = fraction_corner * gamma_corner * dvdx
            explicit_u = (explicit_u + fraction_u * (-(s.P - shift_x(s.P, -1)) / (rho * dx)
                                                     - upwind_advection_u(grid, s.U, s.V))
                          + (tau_xx - shift_x(tau_xx, -1)) / dx
                          + (flux[1:] - flux[:-1]) / dy)
        alpha = dt * fraction_corner * gamma_corner / dyc
        lower, diag, upper = self._diffusion_rows(alpha, dy, fraction_u)
        diag[0] += dt * c_wall * fraction_u[0] / dy[0, 0]
        diag += dt * drag_u
        U_new = solve_tridiagonal(lower, diag, upper, fraction_u * s.U + dt * explicit_u)
        U_drag = U_new
        force_y = np.zeros((ny, grid.nx))
        V_drag = np.zeros((ny, grid.nx))

        if self._two_d:
            # y-face values weighted with the cell heights, so that the face sums equal the
            # cell sums (the halves at the bottom and the lid go to the walls)
            dy_cells = dy * np.ones((1, grid.nx))
            to_v = lambda cells: 0.5 * (cells[1:] * dy_cells[1:] + cells[:-1] * dy_cells[:-1]) / dyc  # noqa: E731
            fraction_v = to_v(fraction)
            drag_v = to_v(sources.K) / rho
            pull_v = to_v(sources.K * sources.V_p) / rho
            tau_xy = fraction_corner * gamma_corner * ((s.U[1:] - s.U[:-1]) / dyc + dvdx)
            explicit_v = (fraction_v * (-(s.P[1:] - s.P[:-1]) / (rho * dyc) - upwind_advection_v(grid, s.U, s.V))
                          + to_v(sources.F_y / rho) + pull_v
                          + (shift_x(tau_xy, 1) - tau_xy) / dx)
            beta = dt * 2.0 * fraction * gamma / dy  # (ny, nx) at the cells
            diag_v = fraction_v + (beta[1:] + beta[:-1]) / dyc + dt * drag_v
            V_star = solve_tridiagonal(-beta[:-1] / dyc, diag_v, -beta[1:] / dyc,
                                       fraction_v * V_in + dt * explicit_v)
            V_new = np.zeros_like(s.V)
            V_new[1:-1] = V_star
            U_drag = U_new
            V_drag = 0.5 * (V_new[1:] + V_new[:-1])
            force_y = sources.F_y + sources.K * (sources.V_p - V_drag)
            # 2. projection (onto div(u) = 0; exact for the fluid fraction of a uniform layer)
            phi = self._poisson.solve(divergence(grid, U_new, V_new) / dt)
            U_new = U_new - dt * (phi - shift_x(phi, -1)) / dx
            V_new[1:-1] -= dt * (phi[1:] - phi[:-1]) / dyc
            P_new = s.P + rho * phi
        else:
            V_new, P_new = s.V, s.P
        force_x = rho * (to_x_faces(f_x) + pull_u - drag_u * U_drag)
        exchange = AppliedExchange(force_x=force_x, force_y=force_y,
                                   U_drag=0.5 * (U_drag + shift_x(U_drag, 1)), V_drag=V_drag, dt=dt)
        step = StepInProgress(self, exchange, (dt, sources, nu_t, fraction, U_new, V_new, P_new))
        self._in_progress = step
        return step

    def _begin_compiled_step(self, dt: float, sources: Sources, nu_t: np.ndarray, gamma_corner: np.ndarray,
                             c_wall: np.ndarray) -> "StepInProgress":
        """Steps 1-2 of a 1DV step (:meth:`begin_step`, nx = 1: no projection) by
        ``cfd._native.momentum_1dv``: the numpy code's U and applied force."""
        s = self._state
        cfg = self.config
        ny = self.grid.ny
        U_new, force_x, info = native.momentum_1dv(dt, cfg.density, cfg.gravity * cfg.slope, self._dy, self._dyc, s.U,
                                                   gamma_corner, float(c_wall[0]), sources.C, sources.F_x, sources.K,
                                                   sources.U_p)
        if info:
            raise np.linalg.LinAlgError(f"tridiagonal system of column 0 is singular (dgtsv info {info})")
        exchange = AppliedExchange(force_x=force_x, force_y=np.zeros((ny, 1)), U_drag=U_new.copy(),
                                   V_drag=np.zeros((ny, 1)), dt=dt)
        step = StepInProgress(self, exchange, (dt, sources, nu_t, 1.0 - sources.C, U_new, s.V, s.P))
        self._in_progress = step
        return step

    def _complete_step(self, dt: float, C: np.ndarray, S_k: np.ndarray, nu_t: np.ndarray, fraction: np.ndarray,
                       U_new: np.ndarray, V_new: np.ndarray, P_new: np.ndarray,
                       exchange: AppliedExchange) -> FlowState:
        """Step 3 of :meth:`begin_step` (k and eps with the new velocity and the old nu_t);
        installs the new state."""
        grid, cfg = self.grid, self.config
        s = self._state
        c = cfg.constants
        nu = cfg.viscosity

        # 3. turbulence: alpha dk/dt = d/dy(alpha D dk/dy) + alpha (P_k + G - eps) + S_k (and eps alike)
        if native.enabled and not self._two_d:  # the same loop compiled (`cfd.native`)
            k_new, eps_new, u_star = self._compiled_turbulence(dt, C, S_k, nu_t, fraction, U_new)
            return self._install_step(U_new, V_new, k_new, eps_new, P_new, dt, u_star, exchange)
        u_star = self.wall_shear_velocity(U_new[0])
        P_k = shear_production(grid, U_new, V_new, nu_t, nu, u_star * np.abs(u_star))
        G = buoyant_production(grid, C, nu_t, cfg)
        k_exp, k_imp, e_exp, e_imp = turbulence_source_split(s.k, s.eps, P_k, G, S_k / fraction, c)
        e_exp = e_exp * self._eps_source_weight
        e_imp = e_imp * self._eps_source_weight
        k_wall, eps_wall = boundary.wall_turbulence(u_star, self._y1, c)
        k_wall = np.maximum(k_wall, K_FLOOR)
        k_new = self._scalar_step(s.k, nu_t, c.sigma_k, k_exp, k_imp, dt, U_new, V_new,
                                  bottom_value=k_wall, top_value=None, fraction=fraction)
        if cfg.surface == "damped":
            eps_top = boundary.surface_dissipation(s.k[-1], cfg.depth, c)
        else:
            eps_top = None
        eps_wall = np.maximum(eps_wall, c.C_mu**0.75 * k_wall**1.5 / self._length_max)
        eps_new = self._scalar_step(s.eps, nu_t, c.sigma_eps, e_exp, e_imp, dt, U_new, V_new,
                                    bottom_value=eps_wall, top_value=eps_top, power_law=True,
                                    fraction=fraction)
        k_new = np.maximum(k_new, K_FLOOR)
        eps_new = np.maximum(eps_new, np.maximum(EPS_FLOOR, c.C_mu**0.75 * k_new**1.5 / self._length_max))
        return self._install_step(U_new, V_new, k_new, eps_new, P_new, dt, u_star, exchange)

    def _install_step(self, U_new, V_new, k_new, eps_new, P_new, dt: float, u_star: np.ndarray,
                      exchange: AppliedExchange) -> FlowState:
        """Make the fields of a completed step the new state."""
        # the new fields were made for this state: adopted, not copied
        self._state = FlowState(U=U_new, V=V_new, k=k_new, eps=eps_new, P=P_new, time=self._state.time + dt,
                                adopt=True)
        self._state_u_star = (self._state, u_star)  # of U_new[0], the new state's U[0]
        self.applied_exchange = exchange
        self._in_progress = None
        return self._state

    def _compiled_turbulence(self, dt: float, C: np.ndarray, S_k: np.ndarray, nu_t: np.ndarray,
                             fraction: np.ndarray, U_new: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Step 3 of a 1DV step by ``cfd._native.complete_1dv``: k, eps and the wall
        function's u* of ``U_new[0]``, as the numpy code of :meth:`_complete_step` gives them."""
        if self._native_constants is None:
            self._native_constants = self._compiled_constants()
        geometry, parameters = self._native_constants
        parameters[0] = dt  # PARAMETERS[0]
        s = self._state
        k_new, eps_new, u_star, info = native.complete_1dv(geometry, parameters, s.k, s.eps, U_new, nu_t, C, S_k,
                                                           fraction)
        if info:  # system 1 (k) or 2 (eps) times ny, plus dgtsv's info
            system, row = divmod(info - 1, self.grid.ny)
            raise np.linalg.LinAlgError(f"tridiagonal system of the {('k', 'eps')[system - 1]} step is singular "
                                        f"(dgtsv info {row + 1})")
        return k_new, eps_new, np.array([u_star])

    def _compiled_constants(self) -> tuple[np.ndarray, np.ndarray]:
        """The grid's and configuration's numbers of ``cfd._native.complete_1dv``, computed
        with numpy's operations as :meth:`_complete_step` computes them (its logs and sqrt of
        constants included), and its scalars (``cfd.native.PARAMETERS``; dt set per step)."""
        grid, cfg = self.grid, self.config
        c = cfg.constants
        heights = self._heights
        geometry = native.geometry(self._dy, self._dyc, heights, self._face_heights, self._face_weight,
                                   np.log(heights[1:] / heights[:-1]), self._eps_source_weight,
                                   concentration_gradient_coefficients(grid))
        smooth = cfg.bed is not BedCondition.ROUGH_WALL
        parameters = native.parameters({
            "dt": 0.0, "nu": cfg.viscosity, "sigma_k": c.sigma_k, "sigma_eps": c.sigma_eps,
            "C1": c.C1, "C2": c.C2, "C3": c.C3, "kappa": c.kappa, "y1": self._y1,
            "wall_log": 0.0 if smooth else np.log(30.0 * self._y1 / cfg.roughness),
            "buoyancy": cfg.relative_density * cfg.gravity * cfg.cos_theta, "S_c": c.S_c,
            "sqrt_C_mu": np.sqrt(c.C_mu), "kappa_y1": c.kappa * self._y1, "C_mu_34": c.C_mu**0.75,
            "length_max": self._length_max,
            "surface_length": c.kappa * boundary.SURFACE_LENGTH_FRACTION * cfg.depth,
            "top_half_dy": (grid.depth - grid.y_centres[-1]) * self._dy[-1, 0],
            "k_floor": K_FLOOR, "eps_floor": EPS_FLOOR, "smooth_E": boundary.SMOOTH_WALL_E,
            "sublayer_y_plus": boundary.SUBLAYER_Y_PLUS, "smooth_wall": float(smooth),
            "damped_surface": float(cfg.surface == "damped"),
            "smooth_iterations": boundary.SMOOTH_WALL_ITERATIONS})
        return geometry, parameters

    @staticmethod
    def _diffusion_rows(alpha: np.ndarray, dy: np.ndarray, inertia: np.ndarray | float = 1.0
                        ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Rows of (a phi - dt d/dy(D d phi/dy)) with zero flux at both ends; alpha = dt D/dyc at
        interior faces, a = ``inertia`` at the cells (the fluid fraction)."""
        ny = dy.shape[0]
        nx = alpha.shape[1]
        below = np.zeros((ny, nx))
        above = np.zeros((ny, nx))
        below[1:] = alpha
        above[:-1] = alpha
        return -below / dy, inertia + (below + above) / dy, -above / dy

    def _scalar_step(self, phi: np.ndarray, nu_t: np.ndarray, sigma: float, explicit: np.ndarray,
                     implicit: np.ndarray, dt: float, U: np.ndarray, V: np.ndarray,
                     bottom_value: np.ndarray, top_value: np.ndarray | None,
                     power_law: bool = False, fraction: np.ndarray | None = None) -> np.ndarray:
        """One step of a k or eps equation in the volume-averaged form, every term times the
        fluid fraction ``fraction`` (the particle source comes divided by it in ``explicit`` and
        ``implicit``); Dirichlet ``bottom_value`` in the first cell, ``top_value`` at the lid
        face (None: zero flux); ``power_law`` takes the y-gradients at the faces from a
        power-law reconstruction (used for eps)."""
        nu = self.config.viscosity
        dy, dyc, dx = self._dy, self._dyc, self.grid.dx
        if fraction is None:
            fraction = np.ones_like(phi)
        rhs = fraction * phi + dt * (fraction * explicit)
        if self._two_d:
            diff_x = to_x_faces(fraction) * (nu + to_x_faces(nu_t) / sigma)
            flux_x = diff_x * (phi - shift_x(phi, -1)) / dx
            rhs = rhs + dt * ((shift_x(flux_x, 1) - flux_x) / dx
                              - fraction * upwind_advection_cells(self.grid, U, V, phi))
        if power_law:
            # The power-law gradient is the gradient at the face, so it takes the
            # diffusivity at the face: nu_t interpolated linearly to the face height
            # (the plain average of the two cells is that only midway between them;
            # next to a wall cell with thinner cells above it underestimates the
            # face value, by up to a quarter, and starves the eps flux from the wall).
            w = self._face_weight
            nu_t_face = (1.0 - w) * nu_t[:-1] + w * nu_t[1:]
            alpha = (dt * (nu + nu_t_face / sigma) / dyc
                     * power_law_gradient_weight(self._heights, self._face_heights, phi))
        else:
            alpha = dt * (nu + to_interior_y_faces(nu_t) / sigma) / dyc
        alpha = alpha * to_interior_y_faces(fraction)
        lower, diag, upper = self._diffusion_rows(alpha, dy, fraction)
        diag += dt * (fraction * implicit)
        if top_value is not None:
            half = self.grid.depth - self.grid.y_centres[-1]
            coef = dt * fraction[-1] * (nu + nu_t[-1] / sigma) / (half * dy[-1, 0])
            diag[-1] += coef
            rhs[-1] += coef * top_value
        diag[0] = 1.0
        upper[0] = 0.0
        rhs[0] = bottom_value
        return solve_tridiagonal(lower, diag, upper, rhs)

    # ---------------------------------------------------------------- steady
    def solve_steady(self, sources: Sources | None = None, tol: float = 1e-7,
                     max_steps: int = 5000, dt: float | None = None) -> FlowState:
        """Iterate to the steady state by pseudo-time stepping.

        Parameters
        ----------
        sources : Sources, optional
            Steady sources (clear water if None).
        tol : float
            Convergence threshold on the relative rate of change of U, k and
            eps per flow time scale h/u*,
            max |phi_new - phi| / (max |phi_new| dt/(h/u*)).
        max_steps : int
            Step limit; a RuntimeError is raised when it is reached.
        dt : float, optional
            Pseudo time step [s]; by default it grows geometrically from
            0.02 h/u* to 0.2 h/u* when nx = 1, and is half the explicit limit
            of :meth:`stable_time_step` (at most 0.2 h/u*) when nx > 1.

        Returns
        -------
        FlowState
            The steady state (also ``self.state``); its time is that of the
            state the iteration started from (pseudo time is not physical).
        """
        t0 = self._state.time
        T = self._time_scale
        step_dt = 0.02 * T if dt is None else dt
        residual = math.inf
        for n in range(1, max_steps + 1):
            if dt is None and self._two_d:
                step_dt = min(self.stable_time_step(0.5), 0.2 * T)
            old = self._state
            new = self.advance(step_dt, sources)
            residual = max(
                float(np.max(np.abs(new.U - old.U)) / np.max(np.abs(new.U))),
                float(np.max(np.abs(new.k - old.k)) / np.max(new.k)),
                float(np.max(np.abs(new.eps - old.eps)) / np.max(new.eps)),
            ) * T / step_dt
            if residual < tol:
                logger.info("steady state after %d steps, residual %.3g", n, residual)
                self._state = FlowState(U=new.U, V=new.V, k=new.k, eps=new.eps, P=new.P, time=t0, adopt=True)
                return self._state
            if dt is None and not self._two_d:
                step_dt = min(step_dt * 1.05, 0.2 * T)
        raise RuntimeError(f"no steady state after max_steps = {max_steps} steps "
                           f"(residual {residual:.3g} > tol = {tol})")
