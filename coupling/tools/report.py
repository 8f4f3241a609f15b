"""Report of one or more run directories: figures, a Markdown/HTML page and a JSON table (DESIGN 8).

Every figure puts all runs side by side, one colour per run, legend ``CASE model``. The
reference lines are those of DESIGN 7:

- rough-bed log law U = (u*/kappa) ln(30 y/k_s), drawn for kappa = 0.41 and 0.3, with
  k_s the case's roughness (0 means the grain diameter) and u* = sqrt(g h i_b);
- Reynolds stress of uniform clear-water flow, -<uv>/u*^2 = 1 - y/h;
- parabolic eddy viscosity nu_t = kappa u* y (1 - y/h);
- Nezu's turbulent kinetic energy, k/u*^2 = 4.78 exp(-2 y/h);
- the kappa diagnostic of the reference study,
  K(y) = (kappa_ref d/u*) (-<uv>/nu_t) (y/d) = (kappa_ref y/u*) dU/dy with kappa_ref = 0.41
  and dU/dy = -<uv>/nu_t. On a log layer of slope 1/kappa, dU/dy = u*/(kappa y), so
  K = kappa_ref/kappa: 1 for kappa = 0.41 and 0.41/0.3 = 1.37 for kappa = 0.3;
- bed-load laws, with Phi = q_s / sqrt((sigma/rho - 1) g d^3) and tau* the Shields number:
  Meyer-Peter & Mueller 8 (tau* - 0.047)^1.5, Wong & Parker 3.97 (tau* - 0.0495)^1.5,
  Fernandez Luque & van Beek 5.7 (tau* - 0.045)^1.5, Nielsen 12 tau*^0.5 (tau* - 0.05),
  Wilson (sheet flow) 12 tau*^1.5.

Profiles are means over the rows of ``/profiles`` recorded in the measured phase
(``phase == 1``; all rows when there are none). Elevations y are those of the fluid grid
(0 at the fluid bed level; y <= 0 only inside an erodible bed).

Observations (optional CSV with a header row, SI units):

- columns ``y`` [m] and ``U`` [m/s], optionally ``case``: a measured velocity profile,
  overlaid on ``velocity_profile.png`` (in the colour of the run of the same case);
- columns ``shields`` and ``Phi``, or ``shields`` and ``q_s`` [m2/s]: measured transport
  rates, overlaid on ``transport_rate.png`` (q_s is made dimensionless with the grain of
  the run of the same case, or of the first run).
"""

from __future__ import annotations

import csv
import html
import json
import logging
import math
from dataclasses import dataclass, field
from pathlib import Path

import h5py
import numpy as np

logger = logging.getLogger(__name__)

KAPPA = 0.41
KAPPA_LOW = 0.3
NEZU_K = 4.78

FIGURES = (
    "velocity_profile.png",
    "reynolds_stress.png",
    "eddy_viscosity.png",
    "tke.png",
    "kappa_diagnostic.png",
    "particle_velocity.png",
    "existence_pdf.png",
    "collision_angles.png",
    "saltation_height.png",
    "concentration.png",
    "transport_rate.png",
)

PROFILE_NAMES = ("U", "V", "k", "eps", "nu_t", "reynolds_stress", "C", "F_x", "S_k")


# -- reference laws -----------------------------------------------------------------
def log_law(y, u_star: float, roughness: float, kappa: float = KAPPA) -> np.ndarray:
    """Rough-bed log law U = (u*/kappa) ln(30 y/k_s) [m/s] at elevations ``y`` [m]."""
    return u_star / kappa * np.log(30.0 * np.asarray(y, dtype=float) / roughness)


def kappa_diagnostic(y, reynolds_stress, nu_t, u_star: float, kappa_ref: float = KAPPA) -> np.ndarray:
    """Kappa diagnostic K(y) = (kappa_ref y / u*) (-<uv> / nu_t) of the reference study.

    Equal to (kappa_ref d/u*)(-<uv>/nu_t)(y/d). In a log layer of slope 1/kappa the local shear
    is dU/dy = -<uv>/nu_t = u*/(kappa y), so K = kappa_ref/kappa: 1 where the profile follows
    the log law with kappa = kappa_ref (0.41), 0.41/0.3 where it follows kappa = 0.3.

    Parameters
    ----------
    y : array
        Elevation above the fluid bed level [m].
    reynolds_stress : array
        -<uv> [m2/s2] (positive in a boundary layer).
    nu_t : array
        Eddy viscosity [m2/s]; where it is not positive K is NaN.
    u_star : float
        Shear velocity [m/s].
    kappa_ref : float
        Von Karman constant that maps to K = 1.
    """
    y = np.asarray(y, dtype=float)
    rs = np.asarray(reynolds_stress, dtype=float)
    nu_t = np.asarray(nu_t, dtype=float)
    with np.errstate(invalid="ignore", divide="ignore"):
        shear = np.where(nu_t > 0.0, rs / np.where(nu_t > 0.0, nu_t, 1.0), np.nan)
    return kappa_ref * y / u_star * shear


def dimensionless_transport(q_s, diameter: float, density_ratio: float, gravity: float):
    """Einstein number Phi = q_s / sqrt((sigma/rho - 1) g d^3), q_s [m2/s]."""
    return np.asarray(q_s, dtype=float) / math.sqrt((density_ratio - 1.0) * gravity * diameter ** 3)


def _excess(tau, critical, power=1.5):
    return np.maximum(np.asarray(tau, dtype=float) - critical, 0.0) ** power


BEDLOAD_LAWS = {
    "Meyer-Peter & Müller": lambda tau: 8.0 * _excess(tau, 0.047),
    "Wong & Parker": lambda tau: 3.97 * _excess(tau, 0.0495),
    "Fernandez Luque & van Beek": lambda tau: 5.7 * _excess(tau, 0.045),
    "Nielsen": lambda tau: 12.0 * np.sqrt(tau) * np.maximum(np.asarray(tau) - 0.05, 0.0),
    "Wilson": lambda tau: 12.0 * np.asarray(tau, dtype=float) ** 1.5,
}


# -- reading runs -------------------------------------------------------------------
@dataclass
class Run:
    """What the report needs of one run directory (all arrays are copies)."""

    path: Path
    case: dict
    summary: dict
    y: np.ndarray                      # fluid cell centres [m]
    profiles: dict                     # name -> measured-phase mean profile (ny)
    statistics: dict = field(default_factory=dict)   # datasets of /statistics
    statistics_attrs: dict = field(default_factory=dict)
    label: str = ""

    # physical parameters, from the stored configuration
    @property
    def diameter(self) -> float:
        return float(self.case["particles"]["diameter"])

    @property
    def depth(self) -> float:
        return float(self.case["flow"]["depth"])

    @property
    def roughness(self) -> float:
        return float(self.case["flow"].get("roughness", 0.0) or self.diameter)

    @property
    def density_ratio(self) -> float:
        return float(self.case["particles"]["density"]) / float(self.case["flow"]["density"])

    @property
    def gravity(self) -> float:
        return float(self.case["flow"]["gravity"])

    @property
    def name(self) -> str:
        return str(self.summary.get("case") or self.case.get("name") or self.path.name)

    @property
    def model(self) -> str:
        return str(self.summary.get("model") or self.case["particles"].get("model", "?"))

    @property
    def bed(self) -> str:
        return str(self.summary.get("bed") or self.case.get("bed", {}).get("kind", "?"))

    @property
    def u_star(self) -> float:
        value = _number(self.summary.get("u_star"))
        if value is None:
            f = self.case["flow"]
            value = math.sqrt(float(f["gravity"]) * float(f["depth"]) * float(f["slope"]))
        return value

    @property
    def shields(self) -> float:
        value = _number(self.summary.get("shields"))
        if value is None:
            value = self.u_star ** 2 / ((self.density_ratio - 1.0) * self.gravity * self.diameter)
        return value

    @property
    def U_mean(self) -> float | None:
        value = _number(self.summary.get("U_mean"))
        if value is None and "U" in self.profiles:
            value = _depth_mean(self.y, self.profiles["U"], self.depth)
        return value

    @property
    def q_s(self) -> float | None:
        value = _number(self.summary.get("q_s"))
        return value if value is not None else _number(self.statistics_attrs.get("q_s"))

    @property
    def Phi(self) -> float | None:
        value = _number(self.summary.get("Phi"))
        if value is None and self.q_s is not None:
            value = float(dimensionless_transport(self.q_s, self.diameter, self.density_ratio, self.gravity))
        return value

    def summary_value(self, key: str):
        """A headline number: from summary.json, else from the statistics attributes."""
        if key in self.summary:
            return self.summary[key]
        value = self.statistics_attrs.get(key)
        return value.item() if isinstance(value, np.generic) else value


def _number(value) -> float | None:
    """A finite float, or None (for None, NaN, inf and non-numbers)."""
    if value is None or isinstance(value, bool):
        return None
    try:
        value = float(value)
    except (TypeError, ValueError):
        return None
    return value if math.isfinite(value) else None


def _depth_mean(y, U, depth) -> float | None:
    inside = (y > 0.0) & np.isfinite(U)
    if not np.any(inside):
        return None
    trapezoid = getattr(np, "trapezoid", None) or np.trapz
    return float(trapezoid(U[inside], y[inside]) / depth)


def measured_mean(profiles: h5py.Group, name: str) -> np.ndarray | None:
    """Mean of the measured-phase rows (phase == 1; all rows when none) of ``profiles[name]``."""
    if name not in profiles or profiles[name].shape[0] == 0:
        return None
    data = np.asarray(profiles[name][...], dtype=float)
    if "phase" in profiles and profiles["phase"].shape[0] == data.shape[0]:
        measured = np.asarray(profiles["phase"][...]) == 1
        if np.any(measured):
            data = data[measured]
    with np.errstate(invalid="ignore"):
        return np.nanmean(data, axis=0)


def load_run(run_dir: Path) -> Run:
    """Read ``run.h5`` (configuration, profiles, statistics) and ``summary.json`` of a run."""
    run_dir = Path(run_dir)
    h5_path = run_dir / "run.h5"
    if not h5_path.is_file():
        raise ValueError(f"{run_dir}: not a run directory (no run.h5)")
    summary = {}
    summary_path = run_dir / "summary.json"
    if summary_path.is_file():
        summary = json.loads(summary_path.read_text(encoding="utf-8"))
    else:
        logger.warning("%s: no summary.json; headline numbers come from run.h5 only", run_dir)
    with h5py.File(h5_path, "r") as h5:
        if "case" not in h5.attrs:
            raise ValueError(f"{h5_path}: no 'case' attribute (the configuration of the run)")
        case = json.loads(h5.attrs["case"])
        y = np.asarray(h5["grid/y_centres"][...], dtype=float)
        profiles = {}
        if "profiles" in h5:
            for name in PROFILE_NAMES:
                mean = measured_mean(h5["profiles"], name)
                if mean is not None:
                    profiles[name] = mean
        statistics, attrs = {}, {}
        if "statistics" in h5:
            g = h5["statistics"]
            statistics = {k: np.asarray(v[...], dtype=float) for k, v in g.items() if isinstance(v, h5py.Dataset)}
            attrs = {k: v for k, v in g.attrs.items()}
    return Run(run_dir, case, summary, y, profiles, statistics, attrs)


def _label_runs(runs: list[Run]) -> None:
    labels = [f"{r.name} {r.model}" for r in runs]
    for i, r in enumerate(runs):
        r.label = labels[i] if labels.count(labels[i]) == 1 else f"{labels[i]} ({r.path.name})"


# -- observations -------------------------------------------------------------------
def read_observations(path: str | Path) -> dict:
    """Measured profiles and/or transport rates from a CSV file (see the module docstring).

    Returns
    -------
    dict
        ``profile``: list of (case or None, y array, U array), and/or ``transport``: list of
        (case or None, shields array, Phi array or None, q_s array or None).

    Raises
    ------
    ValueError
        When the file cannot be read, has no header, lacks the columns of both kinds of
        observation, or holds non-numeric values; the message names the file.
    """
    path = Path(path)
    try:
        with open(path, newline="", encoding="utf-8-sig") as fh:
            rows = list(csv.reader(fh))
    except (OSError, UnicodeDecodeError) as exc:
        raise ValueError(f"observations file {path}: cannot be read ({exc})") from None
    rows = [r for r in rows if any(cell.strip() for cell in r)]
    if not rows:
        raise ValueError(f"observations file {path}: empty (expected a header row with columns "
                         "'y' and 'U', or 'shields' and 'q_s' or 'Phi')")
    header = [h.strip() for h in rows[0]]
    columns = set(header)
    has_profile = {"y", "U"} <= columns
    has_transport = "shields" in columns and ({"q_s", "Phi"} & columns)
    if not has_profile and not has_transport:
        missing_profile = [c for c in ("y", "U") if c not in columns]
        missing_transport = [c for c in ("shields",) if c not in columns]
        if not {"q_s", "Phi"} & columns:
            missing_transport.append("q_s or Phi")
        raise ValueError(
            f"observations file {path}: missing columns {', '.join(repr(c) for c in missing_profile)} "
            f"(for a velocity profile) or {', '.join(repr(c) for c in missing_transport)} "
            f"(for transport rates); header is {header}")
    body = rows[1:]
    if not body:
        raise ValueError(f"observations file {path}: header but no data rows")

    def column(name):
        j = header.index(name)
        values = []
        for line, row in enumerate(body, start=2):
            cell = row[j].strip() if j < len(row) else ""
            if cell == "":
                values.append(math.nan)
                continue
            try:
                values.append(float(cell))
            except ValueError:
                raise ValueError(f"observations file {path}, line {line}: column {name!r} "
                                 f"has a non-numeric value {cell!r}") from None
        return np.array(values)

    cases = ([row[header.index("case")].strip() if header.index("case") < len(row) else "" for row in body]
             if "case" in columns else [""] * len(body))
    groups = sorted(set(cases), key=cases.index)
    out: dict = {}
    if has_profile:
        y, U = column("y"), column("U")
        out["profile"] = []
        for c in groups:
            sel = np.array([x == c for x in cases]) & np.isfinite(y) & np.isfinite(U)
            if np.any(sel):
                out["profile"].append((c or None, y[sel], U[sel]))
    if has_transport:
        tau = column("shields")
        phi = column("Phi") if "Phi" in columns else None
        q = column("q_s") if "q_s" in columns else None
        out["transport"] = []
        for c in groups:
            sel = np.array([x == c for x in cases]) & np.isfinite(tau)
            if np.any(sel):
                out["transport"].append((c or None, tau[sel], None if phi is None else phi[sel],
                                         None if q is None else q[sel]))
    return out


# -- figures ------------------------------------------------------------------------
def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _colours(n: int):
    plt = _pyplot()
    cycle = plt.rcParams["axes.prop_cycle"].by_key().get("color", ["C0"])
    return [cycle[i % len(cycle)] for i in range(n)]


def _save(fig, out: Path, name: str) -> str:
    path = out / name
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    _pyplot().close(fig)
    return name


def _profile_axes(xlabel: str, ylabel: str, title: str):
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(5.6, 4.6))
    ax.set_xlabel(xlabel)
    ax.set_ylabel(ylabel)
    ax.set_title(title, fontsize=10)
    ax.grid(True, alpha=0.3)
    return fig, ax


def _no_data(ax, text="no data in these runs"):
    ax.text(0.5, 0.5, text, transform=ax.transAxes, ha="center", va="center", color="0.4")


def _run_for_case(runs: list[Run], case_name: str | None) -> Run | None:
    if case_name:
        for r in runs:
            if r.name == case_name:
                return r
    return None


def figure_velocity_profile(runs, colours, out: Path, observations: dict) -> str:
    fig, ax = _profile_axes("U [m/s]", "y [m]", "Mean velocity (measured phase) and log laws")
    ax.set_yscale("log")
    drawn = False
    laws = {}  # (u*, k_s, h) -> (colour of the first run with these log laws, lowest cell centre)
    for r, c in zip(runs, colours):
        U = r.profiles.get("U")
        if U is None:
            continue
        above = (r.y > 0.0) & np.isfinite(U)
        ax.plot(U[above], r.y[above], "o-", color=c, ms=3, lw=1.4, label=r.label)
        clear = clear_water_profile(r)
        if clear is not None:
            ax.plot(clear["U"], clear["y"], "--", color=c, lw=0.9, alpha=0.8, label=f"{r.label}: clear water")
        drawn = True
        key = (r.u_star, r.roughness, r.depth)
        colour, y_low = laws.get(key, (c, np.inf))
        laws[key] = (colour, min(y_low, float(r.y[above].min())))
    for (u_star, roughness, depth), (c, y_low) in laws.items():
        c = c if len(laws) > 1 else "k"
        y_line = np.geomspace(max(roughness / 30.0 * 1.05, y_low * 0.8), depth, 100)
        ax.plot(log_law(y_line, u_star, roughness, KAPPA), y_line, "-", color=c, lw=0.8, alpha=0.8)
        ax.plot(log_law(y_line, u_star, roughness, KAPPA_LOW), y_line, ":", color=c, lw=1.0, alpha=0.9)
    for case_name, y, U in observations.get("profile", []):
        match = _run_for_case(runs, case_name)
        colour = colours[runs.index(match)] if match else "k"
        keep = y > 0
        ax.plot(U[keep], y[keep], "s", mfc="none", color=colour, ms=5,
                label=f"measured {case_name}" if case_name else "measured")
        drawn = True
    if not drawn:
        _no_data(ax)
    ax.plot([], [], "-", color="0.4", lw=0.8, label=f"log law κ = {KAPPA}")
    ax.plot([], [], ":", color="0.4", lw=1.0, label=f"log law κ = {KAPPA_LOW}")
    ax.set_xlim(left=0.0)
    ax.legend(fontsize=8, loc="upper left")
    return _save(fig, out, "velocity_profile.png")


def _normalised_profile_figure(runs, colours, out, name, key, scale, xlabel, title, reference, reference_label):
    fig, ax = _profile_axes(xlabel, "y/h", title)
    drawn = False
    for r, c in zip(runs, colours):
        values = r.profiles.get(key)
        if values is None:
            continue
        eta = r.y / r.depth
        ax.plot(values / scale(r), eta, "o-", color=c, ms=3, lw=1.4, label=r.label)
        drawn = True
    if not drawn:
        _no_data(ax)
    eta = np.linspace(0.0, 1.0, 101)
    ax.plot(reference(eta), eta, "k--", lw=1.0, label=reference_label)
    ax.set_ylim(min(0.0, min((r.y.min() / r.depth for r in runs), default=0.0)), 1.0)
    ax.set_xlim(left=0.0)
    ax.legend(fontsize=8)
    return _save(fig, out, name)


def figure_reynolds_stress(runs, colours, out):
    return _normalised_profile_figure(
        runs, colours, out, "reynolds_stress.png", "reynolds_stress", lambda r: r.u_star ** 2,
        "−⟨uv⟩/u*²", "Reynolds stress", lambda eta: 1.0 - eta, "1 − y/h (clear water)")


def figure_eddy_viscosity(runs, colours, out):
    return _normalised_profile_figure(
        runs, colours, out, "eddy_viscosity.png", "nu_t", lambda r: r.u_star * r.depth,
        "ν_t/(u* h)", "Eddy viscosity", lambda eta: KAPPA * eta * (1.0 - eta), f"κ (y/h)(1 − y/h), κ = {KAPPA}")


def figure_tke(runs, colours, out):
    return _normalised_profile_figure(
        runs, colours, out, "tke.png", "k", lambda r: r.u_star ** 2,
        "k/u*²", "Turbulent kinetic energy", lambda eta: NEZU_K * np.exp(-2.0 * eta), "Nezu 4.78 exp(−2y/h)")


_CLEAR_WATER: dict = {}


def clear_water_profile(run: "Run") -> dict | None:
    """The steady clear-water k-epsilon solution of a run's flow condition (same grid), or None.

    It is the reference against which the particles' effect is read: the k-epsilon model has
    a wake of its own, so K departs from 1 in the outer flow even without grains.
    """
    flow, grid = run.case.get("flow", {}), run.case.get("grid", {})
    if run.bed != "fixed" or not flow:
        return None
    key = (flow.get("slope"), run.depth, run.roughness, grid.get("ny", 32), grid.get("stretching", 1.0),
           flow.get("surface", "damped"))
    if key not in _CLEAR_WATER:
        try:
            from cfd.clearwater import clearwater_json

            _CLEAR_WATER[key] = clearwater_json(slope=key[0], depth=key[1], ks=key[2], nx=1, ny=key[3],
                                                stretching=key[4], surface=key[5])["profile"]
        except Exception as exc:  # a report must not fail for want of its reference line
            logger.warning("no clear-water reference for %s: %s", run.label, exc)
            _CLEAR_WATER[key] = None
    profile = _CLEAR_WATER[key]
    return None if profile is None else {k: np.asarray(v, dtype=float) for k, v in profile.items()}


def figure_kappa_diagnostic(runs, colours, out):
    fig, ax = _profile_axes("K = (0.41 y/u*)(−⟨uv⟩/ν_t)", "y/d", "κ diagnostic")
    drawn = False
    y_top = 1.0
    for r, c in zip(runs, colours):
        if "reynolds_stress" not in r.profiles or "nu_t" not in r.profiles:
            continue
        above = r.y > 0.0
        K = kappa_diagnostic(r.y[above], r.profiles["reynolds_stress"][above], r.profiles["nu_t"][above], r.u_star)
        ax.plot(K, r.y[above] / r.diameter, "o-", color=c, ms=3, lw=1.4, label=r.label)
        clear = clear_water_profile(r)
        if clear is not None:
            K_clear = kappa_diagnostic(clear["y"], clear["reynolds_stress"], clear["nu_t"], r.u_star)
            ax.plot(K_clear, clear["y"] / r.diameter, "--", color=c, lw=0.9, alpha=0.8,
                    label=f"{r.label}: clear water")
        y_top = max(y_top, r.depth / r.diameter)
        drawn = True
    if not drawn:
        _no_data(ax)
    ax.axvline(1.0, color="k", ls="--", lw=1.0, label=f"log layer κ = {KAPPA} (K = 1)")
    ax.axvline(KAPPA / KAPPA_LOW, color="k", ls=":", lw=1.2,
               label=f"log layer κ = {KAPPA_LOW} (K = {KAPPA / KAPPA_LOW:.2f})")
    ax.set_xlim(0.0, 3.0)
    ax.set_ylim(0.0, y_top)
    ax.legend(fontsize=8)
    return _save(fig, out, "kappa_diagnostic.png")


def _statistics_profile_figure(runs, colours, out, name, key, transform, xlabel, title, y_key="y"):
    fig, ax = _profile_axes(xlabel, "y/d", title)
    drawn = False
    for r, c in zip(runs, colours):
        values = r.statistics.get(key)
        y = r.statistics.get(y_key) if y_key in r.statistics else None
        if values is None or y is None or len(values) != len(y):
            continue
        x = transform(r, values)
        if x is None or not np.any(np.isfinite(x)):
            continue
        ax.plot(x, y / r.diameter, "o-", color=c, ms=3, lw=1.4, label=r.label)
        drawn = True
    if drawn:
        ax.legend(fontsize=8)
    else:
        _no_data(ax)
    ax.set_xlim(left=0.0)
    return _save(fig, out, name)


def figure_particle_velocity(runs, colours, out):
    def transform(r, u_p):
        U_m = r.U_mean
        return u_p / U_m if U_m else None
    return _statistics_profile_figure(runs, colours, out, "particle_velocity.png", "u_p", transform,
                                      "u_p/U_m", "Mean particle velocity")


def figure_existence_pdf(runs, colours, out):
    return _statistics_profile_figure(runs, colours, out, "existence_pdf.png", "existence_pdf",
                                      lambda r, p: p * r.diameter, "p(y) d", "Existence probability density")


def figure_concentration(runs, colours, out):
    """Concentration from /statistics (on the grid's y_centres), else the measured mean of /profiles/C."""
    fig, ax = _profile_axes("C (volume fraction)", "y/d", "Sediment concentration")
    drawn = False
    for r, c in zip(runs, colours):
        C = r.statistics.get("concentration")
        if C is None or len(C) != len(r.y):
            C = r.profiles.get("C")
        if C is None or not np.any(np.isfinite(C)):
            continue
        ax.plot(C, r.y / r.diameter, "o-", color=c, ms=3, lw=1.4, label=r.label)
        drawn = True
    if drawn:
        ax.legend(fontsize=8)
    else:
        _no_data(ax)
    ax.set_xlim(left=0.0)
    return _save(fig, out, "concentration.png")


def figure_collision_angles(runs, colours, out):
    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(9.0, 3.8), sharey=True)
    for ax, key, title in zip(axes, ("impact_pdf", "rebound_pdf"), ("Impact angle", "Rebound angle")):
        drawn = False
        for r, c in zip(runs, colours):
            pdf, edges = r.statistics.get(key), r.statistics.get("angle_bins")
            if pdf is None or edges is None or len(edges) != len(pdf) + 1 or not np.any(pdf > 0):
                continue
            ax.stairs(pdf, edges, color=c, lw=1.4, label=r.label)
            drawn = True
        if not drawn:
            _no_data(ax, "no bed collisions recorded")
        ax.set_title(title, fontsize=10)
        ax.set_xlabel("angle [°]")
        ax.set_xlim(0.0, 90.0)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("PDF [1/°]")
    handles, labels = axes[0].get_legend_handles_labels()
    if not handles:
        handles, labels = axes[1].get_legend_handles_labels()
    if handles:
        axes[1].legend(handles, labels, fontsize=8)
    return _save(fig, out, "collision_angles.png")


def figure_saltation_height(runs, colours, out):
    fig, ax = _profile_axes("Shields number τ*", "H/d", "Saltation height per hop")
    drawn = False
    for r, c in zip(runs, colours):
        H_mean, H_max = _number(r.summary_value("H_mean")), _number(r.summary_value("H_max"))
        if H_mean is not None:
            ax.plot(r.shields, H_mean / r.diameter, "o", color=c, ms=7, label=f"{r.label}: H_mean")
            drawn = True
        if H_max is not None:
            ax.plot(r.shields, H_max / r.diameter, "^", color=c, ms=7, mfc="none", label=f"{r.label}: H_max")
            drawn = True
    if drawn:
        ax.legend(fontsize=8)
        ax.set_ylim(bottom=0.0)
        ax.set_xlim(0.0, 1.25 * max(r.shields for r in runs))
    else:
        _no_data(ax, "no hops recorded")
    return _save(fig, out, "saltation_height.png")


def figure_transport_rate(runs, colours, out, observations: dict):
    fig, ax = _profile_axes("Shields number τ*", "Φ = q_s / √((σ/ρ − 1) g d³)",
                            "Transport rate and bed-load laws")
    ax.set_xscale("log")
    ax.set_yscale("log")
    taus = [r.shields for r in runs]
    for _, tau, _, _ in observations.get("transport", []):
        taus.extend(float(t) for t in tau if t > 0)
    lo = min([0.03] + [0.7 * t for t in taus])
    hi = max([0.3] + [1.5 * t for t in taus])
    tau = np.geomspace(lo, hi, 300)
    styles = (("k", "-"), ("0.45", "--"), ("darkgreen", "-."), ("purple", ":"), ("saddlebrown", (0, (6, 2))))
    for (name, law), (colour, ls) in zip(BEDLOAD_LAWS.items(), styles):
        phi = law(tau)
        phi = np.where(phi > 0, phi, np.nan)
        ax.plot(tau, phi, color=colour, ls=ls, lw=1.1, label=name)
    phis = []
    for r, c in zip(runs, colours):
        phi = r.Phi
        if phi is None or phi <= 0:
            continue
        erodible = r.bed == "erodible"
        ax.plot(r.shields, phi, "o", color=c, ms=8, mfc=c if erodible else "none", mew=1.6,
                label=f"{r.label} ({'erodible' if erodible else 'fixed, fed'})")
        phis.append(phi)
    for case_name, tau_obs, phi_obs, q_obs in observations.get("transport", []):
        ref = _run_for_case(runs, case_name) or runs[0]
        if phi_obs is None or not np.any(np.isfinite(phi_obs)):
            phi_obs = dimensionless_transport(q_obs, ref.diameter, ref.density_ratio, ref.gravity)
        colour = colours[runs.index(ref)] if _run_for_case(runs, case_name) else "k"
        ax.plot(tau_obs, phi_obs, "s", color=colour, mfc="none", ms=6,
                label=f"measured {case_name}" if case_name else "measured")
        phis.extend(float(p) for p in np.atleast_1d(phi_obs) if np.isfinite(p) and p > 0)
    ax.set_xlim(lo, hi)
    from matplotlib.ticker import FuncFormatter, NullFormatter
    ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v:g}"))
    ax.xaxis.set_minor_formatter(NullFormatter())
    ax.set_xticks([t for t in (0.03, 0.05, 0.1, 0.2, 0.3, 0.5, 1.0, 2.0, 5.0) if lo <= t <= hi])
    top = max([BEDLOAD_LAWS["Wilson"](hi)] + [2.0 * p for p in phis])
    bottom = min([1e-3] + [0.5 * p for p in phis])
    ax.set_ylim(bottom, top)
    ax.legend(fontsize=7, loc="lower right")
    return _save(fig, out, "transport_rate.png")


# -- page ---------------------------------------------------------------------------
CAPTIONS = {
    "velocity_profile.png": "Mean streamwise velocity U over the measured phase against elevation y (log axis), "
                            "with the log laws U = (u*/κ) ln(30 y/k_s) for κ = 0.41 (thin solid) and κ = 0.3 "
                            "(dotted) in the colour of each run.",
    "reynolds_stress.png": "Reynolds stress −⟨uv⟩/u*² against y/h with the clear-water line 1 − y/h.",
    "eddy_viscosity.png": "Eddy viscosity ν_t/(u* h) against y/h with the parabolic profile κ (y/h)(1 − y/h), "
                          "κ = 0.41.",
    "tke.png": "Turbulent kinetic energy k/u*² against y/h with Nezu's law 4.78 exp(−2y/h).",
    "kappa_diagnostic.png": "κ diagnostic K = (0.41 d/u*)(−⟨uv⟩/ν_t)(y/d) = (0.41 y/u*) dU/dy against y/d; "
                            "K = 1 on a log layer with κ = 0.41 and K = 0.41/0.3 ≈ 1.37 on one with κ = 0.3; "
                            "dashed: the clear-water k–ε solution of the same flow condition (fixed-bed runs).",
    "particle_velocity.png": "Mean particle velocity u_p divided by the depth-mean fluid velocity U_m, "
                             "against y/d.",
    "existence_pdf.png": "Existence probability density of the grain elevation, p(y) d, against y/d.",
    "collision_angles.png": "Probability density functions of the impact (left) and rebound (right) angles "
                            "of bed collisions.",
    "saltation_height.png": "Mean (filled circles) and maximum (open triangles) saltation height per hop, "
                            "H/d, against the Shields number.",
    "concentration.png": "x-averaged sediment volume concentration C against y/d.",
    "transport_rate.png": "Dimensionless transport rate Φ against the Shields number with five bed-load laws; "
                          "filled markers are erodible-bed runs, open markers fixed-bed runs whose transport "
                          "is set by the sediment supply.",
}

KAPPA_READING = (
    "The diagnostic K(y) = (κ_ref d/u*)(−⟨uv⟩/ν_t)(y/d) with κ_ref = 0.41 is the local shear dU/dy = "
    "−⟨uv⟩/ν_t scaled by its log-law value u*/(κ_ref y). Where the velocity profile is a log layer of "
    "slope 1/κ it is constant and equal to 0.41/κ: K = 1 on the vertical dashed line means a clear-water "
    "log layer (κ = 0.41), K ≈ 1.37 on the dotted line a log layer with the reduced κ = 0.3 reported over "
    "saltating grains. Departures from both lines near the bed mark the saltation layer, where the "
    "grains take momentum from the flow; near the free surface K falls below 1 as the outer flow "
    "departs from the log law."
)

TABLE_COLUMNS = (
    ("case", "case"), ("model", "model"), ("bed", "bed"), ("shields", "Shields τ*"),
    ("U_mean", "U_mean [m/s]"), ("q_s", "q_s [m²/s]"), ("q_s_target", "q_s target [m²/s]"),
    ("H_mean", "H_mean [m]"), ("H_max", "H_max [m]"), ("grain_contacts", "grain contacts"),
    ("steady_state", "steady state"),
)


def table_row(run: Run) -> dict:
    """The headline numbers of a run as stored in its summary (None where absent or not finite)."""
    row = {"run_dir": str(run.path), "label": run.label, "case": run.name, "model": run.model, "bed": run.bed,
           "shields": run.shields, "U_mean": run.U_mean, "u_star": run.u_star, "q_s": run.q_s, "Phi": run.Phi}
    for key in ("q_s_target", "H_mean", "H_max", "grain_contacts"):
        row[key] = _number(run.summary_value(key))
    steady = run.summary.get("steady_state")
    row["steady_state"] = steady.get("steady") if isinstance(steady, dict) else steady
    return row


def _fmt(value) -> str:
    if value is None or (isinstance(value, float) and not math.isfinite(value)):
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, (int, np.integer)):
        return str(value)
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def model_comparisons(runs: list[Run]) -> list[str]:
    """One sentence per case run with more than one particle model, comparing U_mean and q_s."""
    sentences = []
    by_case: dict[str, list[Run]] = {}
    for r in runs:
        by_case.setdefault(r.name, []).append(r)
    for case_name, group in by_case.items():
        models = {}
        for r in group:
            models.setdefault(r.model, r)
        if len(models) < 2:
            continue
        # the saltation model (the reference study's baseline) first, then alphabetical
        ordered = sorted(models.values(), key=lambda r: (r.model != "saltation", r.model))
        base = ordered[0]
        for other in ordered[1:]:
            parts = []
            for key, unit in (("U_mean", "m/s"), ("q_s", "m²/s")):
                a, b = getattr(base, key), getattr(other, key)
                if a is None or b is None:
                    parts.append(f"{key} is not available for both models")
                    continue
                change = f" ({100.0 * (b - a) / a:+.1f} %)" if a else ""
                parts.append(f"{key} is {_fmt(a)} {unit} with the {base.model} model and {_fmt(b)} {unit} "
                             f"with the {other.model} model{change}")
            sentences.append(f"In case {case_name}, {parts[0]}; {parts[1]}.")
    return sentences


def _markdown(runs, rows, figures, comparisons) -> str:
    lines = ["# bedload report", "",
             f"{len(runs)} run{'s' if len(runs) != 1 else ''}: " + ", ".join(f"{r.label} (`{r.path}`)" for r in runs)
             + ".", "", "## Runs", ""]
    lines.append("| " + " | ".join(title for _, title in TABLE_COLUMNS) + " |")
    lines.append("|" + "---|" * len(TABLE_COLUMNS))
    for row in rows:
        lines.append("| " + " | ".join(_fmt(row[key]) for key, _ in TABLE_COLUMNS) + " |")
    lines.append("")
    if comparisons:
        lines += ["## Saltation and collision models", ""] + [" ".join(comparisons), ""]
    lines += ["## Figures", ""]
    for name in figures:
        lines += [f"![{name}]({name})", "", f"*{name}*: {CAPTIONS[name]}", ""]
    lines += ["## Reading the κ diagnostic", "", KAPPA_READING, ""]
    return "\n".join(lines)


def _html(runs, rows, figures, comparisons) -> str:
    esc = html.escape
    head = "".join(f"<th>{esc(title)}</th>" for _, title in TABLE_COLUMNS)
    body = "".join("<tr>" + "".join(f"<td>{esc(_fmt(row[key]))}</td>" for key, _ in TABLE_COLUMNS) + "</tr>"
                   for row in rows)
    parts = ["<!DOCTYPE html><html><head><meta charset='utf-8'><title>bedload report</title>",
             "<style>body{font-family:sans-serif;max-width:60em;margin:auto}table{border-collapse:collapse}"
             "td,th{border:1px solid #aaa;padding:2px 6px}img{max-width:100%}</style></head><body>",
             "<h1>bedload report</h1>", f"<h2>Runs</h2><table><tr>{head}</tr>{body}</table>"]
    if comparisons:
        parts.append(f"<h2>Saltation and collision models</h2><p>{esc(' '.join(comparisons))}</p>")
    parts.append("<h2>Figures</h2>")
    for name in figures:
        parts.append(f"<figure><img src='{esc(name)}' alt='{esc(name)}'><figcaption><i>{esc(name)}</i>: "
                     f"{esc(CAPTIONS[name])}</figcaption></figure>")
    parts.append(f"<h2>Reading the κ diagnostic</h2><p>{esc(KAPPA_READING)}</p></body></html>")
    return "\n".join(parts)


def make_report(run_dirs: list[Path], out: Path, observations: str | Path | None = None) -> str:
    """Figures, ``report.md``, ``report.html`` and ``report.json`` for ``run_dirs``, written into ``out``.

    Parameters
    ----------
    run_dirs : list of Path
        Run directories (each with ``run.h5`` and, normally, ``summary.json``).
    out : Path
        Directory of the report (created if needed).
    observations : str or Path, optional
        CSV of measured velocity profiles and/or transport rates (module docstring).

    Returns
    -------
    str
        Path of ``report.md``.

    Raises
    ------
    ValueError
        No run directories, a directory without ``run.h5``, or a bad observations file.
    """
    if not run_dirs:
        raise ValueError("no run directories given")
    obs = read_observations(observations) if observations else {}
    runs = [load_run(Path(d)) for d in run_dirs]
    _label_runs(runs)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    colours = _colours(len(runs))

    figures = [
        figure_velocity_profile(runs, colours, out, obs),
        figure_reynolds_stress(runs, colours, out),
        figure_eddy_viscosity(runs, colours, out),
        figure_tke(runs, colours, out),
        figure_kappa_diagnostic(runs, colours, out),
        figure_particle_velocity(runs, colours, out),
        figure_existence_pdf(runs, colours, out),
        figure_collision_angles(runs, colours, out),
        figure_saltation_height(runs, colours, out),
        figure_concentration(runs, colours, out),
        figure_transport_rate(runs, colours, out, obs),
    ]

    rows = [table_row(r) for r in runs]
    comparisons = model_comparisons(runs)
    (out / "report.json").write_text(json.dumps({"runs": rows, "figures": figures, "comparisons": comparisons,
                                                 "observations": str(observations) if observations else None},
                                                indent=2) + "\n", encoding="utf-8")
    (out / "report.html").write_text(_html(runs, rows, figures, comparisons), encoding="utf-8")
    page = out / "report.md"
    page.write_text(_markdown(runs, rows, figures, comparisons), encoding="utf-8")
    logger.info("report of %d runs written to %s", len(runs), page)
    return str(page)
