"""A case: every setting of a coupled run, composed from one dataclass per concern.

A case file is TOML with one table per concern; each table holds only what differs
from the defaults documented here (``bedload cases --defaults`` prints them all)::

    name = "S1"
    [flow]        slope, depth [m], roughness [m] (default: the grain diameter), ...
    [grid]        nx, ny, stretching
    [domain]      length_x [m], width [m]
    [physics]     preset ("default" or "reference": the reference paper's equations)
    [particles]   diameter [m], density [kg/m3], model, drag_law, ...
    [bed]         kind, crest_offset, erodible_layers, deposit_solid [m], settle_time [s], level,
                  sheltering, layout
    [dem]         timestep [s], skin, thermo_every
    [dispersion]  enabled, c_u, c_v, lifetime_factor, redraw_every_step
    [coupling]    interval [s], source_window [s], two_way, flow
    [supply]      q_s [m2/s], tolerance, control_window [s], min_spinup, max_spinup [s], initial_grains,
                  control, max_grains
    [run]         sim_time [s], seed
    [output]      profile_every [s], snapshot_every [s], checkpoint_every [s]

Unknown tables or keys, wrong types and values out of range raise ``ConfigError``
naming the setting, its value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import tomllib
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

from cfd.config import BedCondition, FlowConfig, KEpsilonConstants, flow_condition_checks
from cfd.grid import Grid

from coupling.config.monolayer import MAX_RANDOM_DENSE_GRAINS, fit_hexagonal_lattice, random_dense_count
from coupling.config.packing import deposit_count, deposit_thickness, monolayer_grains, poured_bed_grains
from coupling.config.sediment import shields_number
from coupling.config.settings import (FLOW_MODES, REFERENCE_SETTINGS, BedConfig, BedKind, BedLayout, FlowKind,
                                      ConfigError, DemConfig, DispersionConfig, DomainConfig, ParticleConfig,
                                      PhysicsConfig, check, check_types)

MAX_BED_GRAINS = 2.0e6  # frozen grains of the largest bed accepted


@dataclass(frozen=True)
class GridConfig:
    """Fluid grid resolution.

    Parameters
    ----------
    nx : int
        Cells along x (1 gives the 1DV model of uniform flow).
    ny : int
        Cells along y.
    stretching : float
        Height ratio of neighbouring cells, upper over lower.
    """

    nx: int = 1
    ny: int = 32
    stretching: float = 1.0

    def __post_init__(self) -> None:
        check_types(self, "grid")
        check("grid", "nx", self.nx, 1 <= self.nx <= 2000, "must be in [1, 2000]")
        check("grid", "ny", self.ny, 8 <= self.ny <= 2000, "must be in [8, 2000]")
        check("grid", "stretching", self.stretching, 1.0 <= self.stretching <= 1.2, "must be in [1, 1.2]")


@dataclass(frozen=True)
class CouplingConfig:
    """The exchange between the phases (DESIGN 5).

    Parameters
    ----------
    interval : float
        Coupling interval [s]; a whole number of DEM steps.
    source_window : float
        Time constant of the running average of the grain volume (C) and the turbulence
        source S_k [s]; the drag is not averaged (it enters the fluid as the interval's
        semi-implicit K (U_p - U), exactly minus what the grains receive).
    two_way : bool
        Let the particles act on the fluid.
    flow : str
        ``kepsilon`` (the k-epsilon solution), ``log_law`` (an imposed rough-wall
        log-law flow: one-way coupling, as the appendix of the reference study) or
        ``still`` (water at rest, one-way: settling checks).
    x_average_sources : bool
        Average the particle sources along x before they reach the fluid.
    drag_integration : str
        ``implicit`` (the drag held over an interval is implicit in the grain velocity,
        stable in a dense deposit; ``coupling.coupler.grains.implicit_drag``) or ``explicit``.
    """

    interval: float = 1.0e-3
    source_window: float = 0.05
    two_way: bool = True
    flow: str = "kepsilon"
    x_average_sources: bool = True
    drag_integration: str = "implicit"

    def __post_init__(self) -> None:
        check_types(self, "coupling")
        check("coupling", "drag_integration", self.drag_integration,
              self.drag_integration in ("implicit", "explicit"), "must be one of implicit, explicit")
        check("coupling", "interval", self.interval, 1e-6 <= self.interval <= 0.1, "must be in [1e-6, 0.1] s")
        check("coupling", "source_window", self.source_window, 0 <= self.source_window <= 100,
              "must be in [0, 100] s")
        check("coupling", "flow", self.flow, self.flow in FLOW_MODES, f"must be one of {', '.join(FLOW_MODES)}")
        object.__setattr__(self, "flow", FlowKind(self.flow))


@dataclass(frozen=True)
class SupplyConfig:
    """Sediment supply (DESIGN 4.5).

    Parameters
    ----------
    q_s : float
        Target transport rate per unit width [m2/s] (0 on an erodible bed: an output).
    tolerance : float
        Relative tolerance of the spin-up controller on q_s.
    control_window : float
        Averaging window of the controller [s].
    min_spinup : float
        Shortest spin-up [s], for the flow to adjust to the grains (in case S1 the coupled
        depth-mean velocity settles over 8-10 s).
    max_spinup : float
        Longest spin-up [s]; the grain count is frozen then in any case.
    initial_grains : int
        Mobile grains at the start (0: estimated from q_s).
    control : bool
        Let the controller change the grain count during spin-up (False: keep
        ``initial_grains`` throughout).
    max_grains : int
        Largest count the controller may reach (0: three monolayers of the bed area).
    """

    q_s: float = 5.21e-4
    tolerance: float = 0.1
    control_window: float = 0.5
    min_spinup: float = 10.0
    max_spinup: float = 20.0
    initial_grains: int = 0
    control: bool = True
    max_grains: int = 0

    def __post_init__(self) -> None:
        check_types(self, "supply")
        check("supply", "max_grains", self.max_grains, 0 <= self.max_grains <= 10_000_000, "must be in [0, 1e7]")
        check("supply", "q_s", self.q_s, 0 <= self.q_s <= 0.1, "must be in [0, 0.1] m2/s")
        check("supply", "tolerance", self.tolerance, 0.005 <= self.tolerance <= 1, "must be in [0.005, 1]")
        check("supply", "control_window", self.control_window, 0.01 <= self.control_window <= 100,
              "must be in [0.01, 100] s")
        check("supply", "max_spinup", self.max_spinup, 0 <= self.max_spinup <= 1e4, "must be in [0, 1e4] s")
        check("supply", "min_spinup", self.min_spinup, 0 <= self.min_spinup <= self.max_spinup,
              "must be in [0, supply.max_spinup] s")
        check("supply", "initial_grains", self.initial_grains, 0 <= self.initial_grains <= 10_000_000,
              "must be in [0, 1e7]")


@dataclass(frozen=True)
class RunConfig:
    """Length and seed of a run.

    Parameters
    ----------
    sim_time : float
        Simulated time of the measured phase [s] (after the spin-up).
    seed : int
        Seed of every random choice (bed packing, grain placement, fluctuations).
    overlap : bool
        Serial runs: while LIGGGHTS advances an interval, a worker thread does what of it
        the grains of the interval do not see (k and eps of the fluid step, the budget,
        the statistics: ``coupling.coupler.overlap``). The results are identical either
        way. Off by default: on this project's 2-core machine LIGGGHTS ran 10-22 % slower
        beside the worker thread, more than the worker's work costs when done after it
        (2026-12-21, alternating runs of ``coupling.tools.bench.measure``: coupled/DEM
        1.306 overlapped against 1.254 sequential at the default case, medians of 3 pairs;
        1.17-1.18 against 1.11-1.15 at the two-way erodible point, 2 pairs; README
        "Speed"). Turn it on where a second core is free and does not slow the first.
        Runs on several MPI ranks never overlap (every core runs a rank).
    """

    sim_time: float = 2.0
    seed: int = 1
    overlap: bool = False

    def __post_init__(self) -> None:
        check_types(self, "run")
        check("run", "sim_time", self.sim_time, 0 < self.sim_time <= 1e5, "must be in (0, 1e5] s")
        check("run", "seed", self.seed, 0 <= self.seed < 2 ** 31, "must be in [0, 2^31)")


@dataclass(frozen=True)
class OutputConfig:
    """What is written and how often (simulated time).

    Parameters
    ----------
    profile_every : float
        x-averaged fluid profiles and transport rate [s].
    snapshot_every : float
        Fluid fields and particle snapshots [s].
    checkpoint_every : float
        Checkpoints [s].
    """

    profile_every: float = 0.05
    snapshot_every: float = 0.5
    checkpoint_every: float = 1.0

    def __post_init__(self) -> None:
        check_types(self, "output")
        for name in ("profile_every", "snapshot_every", "checkpoint_every"):
            value = getattr(self, name)
            check("output", name, value, 1e-4 <= value <= 1e5, "must be in [1e-4, 1e5] s")


@dataclass(frozen=True)
class FlowSettings:
    """The flow condition as a case file gives it (``[flow]``): the settings of
    ``cfd.config.FlowConfig`` that a case chooses, with the same allowed ranges
    (``cfd.config.flow_condition_checks``); ``Case.flow_config`` completes it with the bed
    condition and the sediment density.

    ``roughness`` 0 means: equal to the grain diameter (DESIGN 3.1).
    """

    slope: float = 0.03
    depth: float = 0.0385
    roughness: float = 0.0
    density: float = 1000.0
    viscosity: float = 1.0e-6
    gravity: float = 9.81
    surface: str = "damped"

    def __post_init__(self) -> None:
        check_types(self, "flow")
        # the ranges of cfd.config.FlowConfig; roughness 0 stands for the grain diameter
        roughness = self.roughness if self.roughness != 0 else 0.5 * self.depth
        for name, value, ok, allowed in flow_condition_checks(self.slope, self.depth, roughness, self.density,
                                                              self.viscosity, self.gravity, self.surface):
            if name == "roughness":
                value, allowed = self.roughness, f"in [0, depth = {self.depth}) m (0 = the grain diameter)"
            check("flow", name, value, ok, f"must be {allowed}")


SECTIONS: dict[str, type] = {
    "physics": PhysicsConfig, "flow": FlowSettings, "grid": GridConfig, "domain": DomainConfig, "particles": ParticleConfig,
    "bed": BedConfig, "dem": DemConfig, "dispersion": DispersionConfig, "coupling": CouplingConfig,
    "supply": SupplyConfig, "run": RunConfig, "output": OutputConfig,
}


@dataclass(frozen=True)
class Case:
    """Every setting of one coupled run."""

    name: str = "custom"
    physics: PhysicsConfig = field(default_factory=PhysicsConfig)
    flow: FlowSettings = field(default_factory=FlowSettings)
    grid: GridConfig = field(default_factory=GridConfig)
    domain: DomainConfig = field(default_factory=DomainConfig)
    particles: ParticleConfig = field(default_factory=ParticleConfig)
    bed: BedConfig = field(default_factory=BedConfig)
    dem: DemConfig = field(default_factory=DemConfig)
    dispersion: DispersionConfig = field(default_factory=DispersionConfig)
    coupling: CouplingConfig = field(default_factory=CouplingConfig)
    supply: SupplyConfig = field(default_factory=SupplyConfig)
    run: RunConfig = field(default_factory=RunConfig)
    output: OutputConfig = field(default_factory=OutputConfig)

    def __post_init__(self) -> None:
        check("case", "name", self.name, isinstance(self.name, str) and 0 < len(self.name) <= 100,
              "must be a string of 1 to 100 characters")
        if self.physics.preset == "reference":
            for section, settings in REFERENCE_SETTINGS.items():
                for key, value in settings.items():
                    given = getattr(getattr(self, section), key)
                    check(section, key, given, given == value,
                          f"conflicts with physics.preset = 'reference', which sets {section}.{key} = {value!r}: "
                          "remove the setting or the preset")
        steps = self.coupling.interval / self.dem.timestep
        check("coupling", "interval", self.coupling.interval, abs(steps - round(steps)) < 1e-6 * steps
              and round(steps) >= 1,
              f"must be a positive whole multiple of dem.timestep = {self.dem.timestep} s")
        check("bed", "kind", self.bed.kind, not (self.bed.kind is BedKind.ERODIBLE and self.particles.model != "collision"),
              "erodible needs particles.model = 'collision' (a deposit is a granular bed)")
        check("particles", "density", self.particles.density, self.particles.density > self.flow.density,
              f"must exceed the fluid density flow.density = {self.flow.density} kg/m3")
        d = self.particles.diameter
        check("particles", "diameter", d, d < 0.5 * self.flow.depth,
              f"must be below half the depth flow.depth = {self.flow.depth} m")
        check("domain", "length_x", self.domain.length_x, self.domain.length_x >= 4 * d,
              f"must be at least 4 grain diameters ({4 * d} m)")
        check("domain", "width", self.domain.width, self.domain.width >= 4 * d,
              f"must be at least 4 grain diameters ({4 * d} m)")
        bed_grains = poured_bed_grains(self.domain.length_x * self.domain.width, d)
        check("domain", "length_x", self.domain.length_x, bed_grains <= MAX_BED_GRAINS,
              f"with domain.width = {self.domain.width} m and particles.diameter = {d} m the frozen bed "
              f"needs {bed_grains:.3g} grains, more than {MAX_BED_GRAINS:.0f}: use a smaller domain or larger grains")
        if self.bed.layout in (BedLayout.HEXAGONAL_ALONG, BedLayout.HEXAGONAL_ACROSS):
            fit_hexagonal_lattice(self.bed.layout, self.domain.length_x, self.domain.width, d)  # or ConfigError
        if self.bed.layout is BedLayout.RANDOM_DENSE:
            n = random_dense_count(self.domain.length_x, self.domain.width, d)
            check("bed", "layout", self.bed.layout.value, n <= MAX_RANDOM_DENSE_GRAINS,
                  f"on a {self.domain.length_x} m x {self.domain.width} m slab of "
                  f"{d} m grains: its quench is built for at most {MAX_RANDOM_DENSE_GRAINS} grains, the slab "
                  f"needs {n} (use bed.layout = 'settled' or a hexagonal lattice, or a smaller slab)")
        if self.bed.kind is BedKind.ERODIBLE:
            area = self.domain.length_x * self.domain.width
            thickness = deposit_thickness(deposit_count(self.bed, area, d), area, d)
            name = "deposit_solid" if self.bed.deposit_solid > 0 else "erodible_layers"
            check("bed", name, getattr(self.bed, name), thickness <= 0.5 * self.flow.depth,
                  f"gives a deposit about {thickness:.4f} m thick, more than half the depth flow.depth = "
                  f"{self.flow.depth} m")
        y1 = self.fluid_grid(y_bottom=0.0).y_centres[0]
        ks = self.roughness
        check("grid", "ny", self.grid.ny, y1 > ks / 30.0,
              f"gives a first cell centre {y1:.2e} m below k_s/30 = {ks / 30:.2e} m: use fewer cells or less stretching")

    # -- derived -------------------------------------------------------------------
    @property
    def roughness(self) -> float:
        """Equivalent roughness k_s [m]: the case's, or the grain diameter."""
        return self.flow.roughness or self.particles.diameter

    @property
    def contact_restitution(self) -> float:
        """Restitution e given to the engine for grain-grain and grain-bed contacts [-]
        (``ParticleConfig.contact_restitution`` at the case's u*)."""
        return self.particles.contact_restitution(self.shear_velocity, self.flow.density, self.flow.viscosity)

    @property
    def impact_stokes_estimate(self) -> float:
        """Impact Stokes number of the characteristic impact speed 2 u* [-]."""
        return self.particles.impact_stokes_estimate(self.shear_velocity, self.flow.density, self.flow.viscosity)

    @property
    def max_grains(self) -> int:
        """Largest mobile-grain count of the spin-up controller: the case's, or three monolayers."""
        if self.supply.max_grains:
            return self.supply.max_grains
        area = self.domain.length_x * self.domain.width
        return int(3 * monolayer_grains(area, self.particles.diameter))

    @property
    def steps_per_interval(self) -> int:
        return int(round(self.coupling.interval / self.dem.timestep))

    @property
    def shear_velocity(self) -> float:
        return math.sqrt(self.flow.gravity * self.flow.depth * self.flow.slope)

    @property
    def shields(self) -> float:
        """Shields number of the clear-water bed shear, u*^2 / ((sigma/rho - 1) g d)."""
        return shields_number(self.shear_velocity, self.particles.density / self.flow.density,
                              self.flow.gravity, self.particles.diameter)

    def flow_config(self, bed: BedCondition | None = None) -> FlowConfig:
        """The fluid's settings; the bed condition follows the bed kind unless given."""
        if bed is None:
            bed = BedCondition.ROUGH_WALL if self.bed.kind is BedKind.FIXED else BedCondition.NO_SLIP
        f = self.flow
        return FlowConfig(slope=f.slope, depth=f.depth, roughness=self.roughness, density=f.density,
                          viscosity=f.viscosity, gravity=f.gravity, surface=f.surface, bed=bed,
                          sediment_density=self.particles.density, constants=KEpsilonConstants())

    def fluid_grid(self, y_bottom: float = 0.0) -> Grid:
        return Grid(length_x=self.domain.length_x, nx=self.grid.nx, depth=self.flow.depth, ny=self.grid.ny,
                    stretching=self.grid.stretching, y_bottom=y_bottom)

    # -- (de)serialisation ---------------------------------------------------------
    def to_dict(self) -> dict[str, Any]:
        """Plain data (tuples as lists), as a case file or the JSON of a result holds it."""
        out: dict[str, Any] = {"name": self.name}
        for name in SECTIONS:
            out[name] = {k: (list(v) if isinstance(v, tuple) else v)
                         for k, v in dataclasses.asdict(getattr(self, name)).items()}
        return out

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), sort_keys=True)

    def replace(self, **sections: dict[str, Any]) -> "Case":
        """A variant: ``case.replace(particles={"model": "collision"})``.

        ``case.replace(physics={"preset": "reference"})`` sets the preset's particle, bed and DEM
        settings (``REFERENCE_SETTINGS``) over this case's; settings given in the same call
        are checked against them as a case file's are.
        """
        base = self.to_dict()
        if isinstance(sections.get("physics"), dict) and sections["physics"].get("preset") == "reference":
            for section, settings in REFERENCE_SETTINGS.items():
                base[section].update(settings)
        return case_from_dict(_merge(base, sections))


def _merge(base: dict, update: dict) -> dict:
    out = {k: (dict(v) if isinstance(v, dict) else v) for k, v in base.items()}
    for key, value in update.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key].update(value)
        else:
            out[key] = value
    return out


def _build_section(name: str, cls: type, values: Any) -> Any:
    if not isinstance(values, dict):
        raise ConfigError(f"[{name}] must be a table of settings, got {values!r}")
    known = {f.name for f in fields(cls)}
    unknown = sorted(set(values) - known)
    if unknown:
        raise ConfigError(f"[{name}] has no setting {unknown[0]!r}; known settings: {', '.join(sorted(known))}")
    try:
        return cls(**values)
    except TypeError as exc:  # e.g. a value whose type makes a comparison fail
        raise ConfigError(f"[{name}]: {exc}") from None


def apply_preset(data: dict[str, Any]) -> dict[str, Any]:
    """The case data with the particle, bed and DEM settings of its ``[physics] preset`` filled in.

    ``reference`` fills in ``REFERENCE_SETTINGS`` where ``[particles]``, ``[bed]`` and ``[dem]`` leave them
    out; a setting given with another value is refused, naming it (``Case`` checks it).
    ``default`` changes nothing: the defaults of ``ParticleConfig`` are the default physics.
    """
    physics = data.get("physics", {})
    if not isinstance(physics, dict) or physics.get("preset") != "reference":
        return data
    out = dict(data)
    for section, settings in REFERENCE_SETTINGS.items():
        given = data.get(section, {})
        if isinstance(given, dict):
            out[section] = {**settings, **given}
    return out


def case_from_dict(data: dict[str, Any]) -> Case:
    """Build and check a case from nested plain data (a parsed TOML file)."""
    if not isinstance(data, dict):
        raise ConfigError("a case must be a table of tables")
    unknown = sorted(set(data) - set(SECTIONS) - {"name", "description"})
    if unknown:
        raise ConfigError(f"unknown table or key {unknown[0]!r}; known: name, description, {', '.join(SECTIONS)}")
    kwargs: dict[str, Any] = {}
    if "name" in data:
        kwargs["name"] = data["name"]
    data = apply_preset(data)
    for name, cls in SECTIONS.items():
        if name in data:
            kwargs[name] = _build_section(name, cls, data[name])
    try:
        return Case(**kwargs)
    except TypeError as exc:
        raise ConfigError(str(exc)) from None


def load_case(path: str | Path) -> Case:
    """Read a case file; errors name the file and the setting."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text())
    except FileNotFoundError:
        raise ConfigError(f"case file {str(path)!r} does not exist") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as exc:
        raise ConfigError(f"case file {str(path)!r} is not valid TOML: {exc}") from None
    data.setdefault("name", path.stem)
    try:
        return case_from_dict(data)
    except ConfigError as exc:
        raise ConfigError(f"{path.name}: {exc}") from None
