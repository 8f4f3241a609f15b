"""Particle statistics of the measured phase (DESIGN 8), accumulated incrementally.

Per coupling interval, from the grains sampled by the coupler:

- transport rate q_s = sum(V u_p) / (L_x W) [m2/s] (V the real sediment volume);
- mean particle velocity profile u_p(y) and existence probability density p(y) of the
  grain elevation (bins of ``bin_width`` in y above the fluid bed level);
- bed collisions: a grain near the bed whose vertical velocity turns from downward to
  upward between two samples has hit the bed; its impact angle atan(-v_in/u_in) and its
  rebound angle atan(v_out/u_out) are recorded (PDFs), and the hop that ended there gives
  a saltation height: the highest elevation of the grain centre since its previous
  impact minus its elevation at this impact;
- hop length: the streamwise distance a grain travelled between two consecutive bed
  collisions, from its unwrapped x (the periodic jump of x is undone between samples);
  counted only for hops whose first collision was seen (a grain's first hop after it
  appears, or after a gap, has an unknown start). The hop *height* keeps its older rule:
  it counts the first, partial hop too (from the highest elevation since the grain was
  first seen), so ``n_hop_lengths`` <= ``n_hops``;
- impact Stokes number St = sigma v_n d / (9 rho nu) (DESIGN 4.3) of every bed collision,
  v_n = -v_in the bed-normal speed of the last sample before the reversal; kept as a
  histogram of log10 St (``STOKES_BINS``, 0.02 decades wide) from which the median and the
  10 and 90 % points are read (linear in log St inside a bin: resolution 2.3 % of St);
- mean velocity of the moving grains, u_p_mean = sum u / N over every (grain, interval)
  sample of a grain that moves, i.e. whose speed sqrt(u^2 + v^2) exceeds ``moving_speed``
  (grains at rest in bed pockets left out): a mean over grains and time, each sample of a
  moving grain weighted equally;
- concentration profile C(y) from the projected grain volumes (x-averaged);
- grain-grain contacts from the engine, sampled every ``contact_every`` intervals.
- grain-lid contacts from the engine, every interval (``GranularBed.new_lid_contacts``:
  contacts that began in the interval, already summed over the ranks).

For the standard errors of the time averages (``coupling.driver.uncertainty``), one value
per sample (interval) is kept of: q_s, the sum and count of the moving grains' u, the sums
and counts of hop heights and hop lengths (``SERIES``).

Everything is kept as sums (numpy arrays and counters), so MPI ranks reduce them
with one sum and checkpoints store them as they are. The hop tracker is per-grain
memory: under MPI the rows of grains that moved to another rank follow them there
(``coupling.kernels.handover``); the tracker notes the sample at which it last saw each id, and a
reversal counts only between consecutive samples (never against a stale velocity).

The per-grain loops of ``record`` (profile bins, hop tracker, collisions) run compiled when
the compiled kernels are there (``coupling.kernels.native``), with the same results to the
bit; the numpy code here is their definition.
"""

from __future__ import annotations

import math
from array import array
from dataclasses import dataclass

import numpy as np

from coupling.driver.uncertainty import batch_means, ratio_batch_means
from coupling.kernels import native
from coupling.kernels.handover import hand_over

ANGLE_BINS = np.linspace(0.0, 90.0, 46)  # degrees
_ANGLE_BIN_WIDTH = ANGLE_BINS[1] - ANGLE_BINS[0]
_ANGLE_BINS_PER_DEGREE = 1.0 / _ANGLE_BIN_WIDTH
STOKES_BINS = np.linspace(-2.0, 5.0, 351)  # log10 St, 0.02 decades per bin
#: per-sample series kept for the standard errors (sums over this rank's grains, except q_s)
SERIES = ("q_s", "u_moving_sum", "n_moving", "hop_sum", "hop_count", "hop_length_sum", "hop_length_count")


def histogram_quantile(counts: np.ndarray, edges: np.ndarray, q: float) -> float:
    """The q-quantile (0 < q < 1) of values binned as ``counts`` in ``edges``, linear inside a bin
    (nan when the histogram is empty)."""
    total = counts.sum()
    if total <= 0:
        return math.nan
    cdf = np.concatenate([[0.0], np.cumsum(counts) / total])
    return float(np.interp(q, cdf, edges))  # where q falls on a plateau (empty bins), any point of it


def _angle_histogram(angles: np.ndarray) -> np.ndarray:
    """Counts of angles in (0, 90] degrees in the bins of ANGLE_BINS (90 in the last one)."""
    n_bins = len(ANGLE_BINS) - 1
    index = np.minimum((angles * _ANGLE_BINS_PER_DEGREE).astype(np.intp), n_bins - 1)
    return np.bincount(index, minlength=n_bins)


@dataclass
class HopTracker:
    """Per-id memory for collision and hop detection (arrays indexed by atom id).

    ``last_sample`` is the sample number at which the id was last seen on this rank.
    """

    last_v: np.ndarray
    last_u: np.ndarray
    max_y: np.ndarray
    seen: np.ndarray
    last_sample: np.ndarray
    last_x: np.ndarray
    path_x: np.ndarray  # streamwise distance since the last collision [m]; nan: start unknown

    @classmethod
    def empty(cls) -> "HopTracker":
        return cls(np.zeros(0), np.zeros(0), np.full(0, -np.inf), np.zeros(0, dtype=bool),
                   np.zeros(0, dtype=np.int64), np.zeros(0), np.full(0, np.nan))

    def grow(self, max_id: int) -> None:
        size = self.last_v.size
        if max_id < size:
            return
        pad = max(max_id + 1, 2 * size, 64) - size
        self.last_v = np.concatenate([self.last_v, np.zeros(pad)])
        self.last_u = np.concatenate([self.last_u, np.zeros(pad)])
        self.max_y = np.concatenate([self.max_y, np.full(pad, -np.inf)])
        self.seen = np.concatenate([self.seen, np.zeros(pad, dtype=bool)])
        self.last_sample = np.concatenate([self.last_sample, np.zeros(pad, dtype=np.int64)])
        self.last_x = np.concatenate([self.last_x, np.zeros(pad)])
        self.path_x = np.concatenate([self.path_x, np.full(pad, np.nan)])


class ParticleStatistics:
    """Sums over the measured phase of the statistics listed in the module docstring.

    Parameters
    ----------
    depth : float
        Water depth h [m]; the profiles span [y_low, h].
    y_low : float
        Lowest elevation of the profiles [m] (the fluid bottom, or below the crest).
    bin_width : float
        Height of the profile bins [m].
    area : float
        Bed area L_x W [m2].
    grain_volume : float
        Real sediment volume of a grain [m3].
    near_bed : float
        A velocity reversal counts as a bed collision when the grain centre is below
        this elevation [m] (about one diameter above the crest).
    length_x : float
        Streamwise period L_x [m] (to unwrap x for hop lengths).
    stokes_per_speed : float
        St per unit impact speed, sigma d / (9 rho nu) [s/m] (sigma the real grain density).
    moving_speed : float
        A grain moves when its speed exceeds this [m/s].
    """

    def __init__(self, depth: float, y_low: float, bin_width: float, area: float, grain_volume: float,
                 near_bed: float, length_x: float, stokes_per_speed: float, moving_speed: float):
        self.edges = np.arange(y_low, depth + bin_width, bin_width)
        self.area = area
        self.grain_volume = grain_volume
        self.near_bed = near_bed
        self.length_x = length_x
        self.stokes_per_speed = stokes_per_speed
        self.moving_speed = moving_speed
        nb = len(self.edges) - 1
        self.count = np.zeros(nb)
        self.sum_u = np.zeros(nb)
        self.sum_v = np.zeros(nb)
        self.sum_concentration = None
        self.samples = 0
        self.sum_q = 0.0
        self.sum_q2 = 0.0
        self.impact_hist = np.zeros(len(ANGLE_BINS) - 1)
        self.rebound_hist = np.zeros(len(ANGLE_BINS) - 1)
        self.n_impacts = 0
        self.sum_hop = 0.0
        self.max_hop = 0.0
        self.n_hops = 0
        self.stokes_hist = np.zeros(len(STOKES_BINS) - 1)
        self.series = {name: array("d") for name in SERIES}  # 8 bytes a sample
        self._hops_now = [0.0, 0, 0.0, 0]  # this sample's hop sums and counts (heights, lengths)
        self.sum_contacts = 0.0
        self.contact_samples = 0
        self.lid_contacts = 0
        self.sum_grains = 0.0
        self.tracker = HopTracker.empty()
        self._held = np.zeros(0, dtype=np.int64)  # ids sampled here last time (MPI hand-over)

    @property
    def _inv_bin_width(self) -> float:
        return 1.0 / (self.edges[1] - self.edges[0])

    @property
    def centres(self) -> np.ndarray:
        return 0.5 * (self.edges[1:] + self.edges[:-1])

    def transport_rate(self, u: np.ndarray) -> float:
        """Instantaneous q_s = sum(V u_p)/(L_x W) of this rank's grains [m2/s]."""
        return float(self.grain_volume * u.sum() / self.area)  # np.sum's reduction, without its dispatch

    def record(self, ids, x, y, u, v, q_s: float, concentration_profile: np.ndarray | None = None,
               comm=None) -> None:
        """Add one interval's sample (this rank's grains; q_s already summed over ranks).

        With ``comm`` (more than one rank) the call is collective: the hop memory of
        grains that changed rank is handed over.
        """
        self.samples += 1
        if comm is not None and comm.Get_size() > 1:
            ids = np.asarray(ids)
            t = self.tracker
            t.grow(max(int(ids.max()) if len(ids) else 0, int(self._held.max()) if len(self._held) else 0))
            hand_over(comm, self._held, ids, [t.last_v, t.last_u, t.max_y, t.seen, t.last_sample, t.last_x,
                                              t.path_x])
            self._held = np.array(ids, dtype=np.int64)
        self.sum_q += q_s
        self.sum_q2 += q_s * q_s
        self.sum_grains += len(ids)
        u, v = np.asarray(u, dtype=float), np.asarray(v, dtype=float)
        self.series["q_s"].append(float(q_s))
        if native.enabled:  # the same loop compiled (`coupling.kernels.native`)
            u_moving, n_moving = native.profiles(y, u, v, self.edges[0], self._inv_bin_width, self.moving_speed,
                                                 self.count, self.sum_u, self.sum_v)
            self.series["u_moving_sum"].append(u_moving)
            self.series["n_moving"].append(n_moving)
        else:
            moving = u * u + v * v > self.moving_speed * self.moving_speed
            self.series["u_moving_sum"].append(float(u[moving].sum()))
            self.series["n_moving"].append(int(moving.sum()))
            nb = len(self.count)
            which = np.floor((np.asarray(y) - self.edges[0]) * self._inv_bin_width)
            inside = (which >= 0.0) & (which < nb)
            w = which[inside].astype(np.intp)
            self.count += np.bincount(w, minlength=nb)
            self.sum_u += np.bincount(w, weights=u[inside], minlength=nb)
            self.sum_v += np.bincount(w, weights=v[inside], minlength=nb)
        if concentration_profile is not None:
            if self.sum_concentration is None:
                self.sum_concentration = np.zeros_like(concentration_profile)
            self.sum_concentration += concentration_profile
        self._hops_now = [0.0, 0, 0.0, 0]
        self._collisions(np.asarray(ids), np.asarray(x, dtype=float), y, u, v)
        for name, value in zip(("hop_sum", "hop_count", "hop_length_sum", "hop_length_count"), self._hops_now):
            self.series[name].append(value)

    def _collisions(self, ids, x, y, u, v) -> None:
        if not len(ids):
            return
        t = self.tracker
        t.grow(int(ids.max()))
        if native.enabled:  # the same loop compiled (`coupling.kernels.native`)
            self._collisions_compiled(ids, x, y, u, v)
            return
        seen = t.seen[ids] & (t.last_sample[ids] == self.samples - 1)
        t.max_y[ids[~seen]] = -np.inf  # new here (or back after a gap): its hop is unknown
        t.path_x[ids[~seen]] = np.nan
        # streamwise displacement since the last sample, the periodic jump of x undone
        step = x - t.last_x[ids]
        step -= self.length_x * np.round(step / self.length_x)
        t.path_x[ids[seen]] += step[seen]
        hit = seen & (t.last_v[ids] < 0.0) & (v > 0.0) & (y < self.near_bed)
        if np.any(hit):
            self._bin_hits(t.last_u[ids[hit]], t.last_v[ids[hit]], u[hit], v[hit])
            self.n_impacts += int(hit.sum())
            hop = t.max_y[ids[hit]] - y[hit]
            valid = np.isfinite(hop) & (hop > 0.0)
            if np.any(valid):
                self.sum_hop += float(hop[valid].sum())
                self.max_hop = max(self.max_hop, float(hop[valid].max()))
                self.n_hops += int(valid.sum())
                self._hops_now[0] += float(hop[valid].sum())
                self._hops_now[1] += int(valid.sum())
            length = t.path_x[ids[hit]]
            known = np.isfinite(length)
            if np.any(known):
                self._hops_now[2] += float(length[known].sum())
                self._hops_now[3] += int(known.sum())
            t.max_y[ids[hit]] = y[hit]
            t.path_x[ids[hit]] = 0.0
        t.max_y[ids] = np.maximum(t.max_y[ids], y)
        t.last_v[ids] = v
        t.last_u[ids] = u
        t.last_x[ids] = x
        t.seen[ids] = True
        t.last_sample[ids] = self.samples

    def _bin_hits(self, u_in, v_in, u_out, v_out) -> None:
        """The impact and rebound angles and the impact Stokes numbers of bed collisions (the
        velocities of the last sample before each and of the first after) into their histograms."""
        impact = np.degrees(np.arctan2(-v_in, np.abs(u_in)))
        rebound = np.degrees(np.arctan2(v_out, np.abs(u_out)))
        self.impact_hist += _angle_histogram(impact)
        self.rebound_hist += _angle_histogram(rebound)
        stokes = np.log10(np.maximum(self.stokes_per_speed * -v_in, 1e-300))
        self.stokes_hist += np.histogram(np.clip(stokes, STOKES_BINS[0], STOKES_BINS[-1]), STOKES_BINS)[0]

    def _collisions_compiled(self, ids, x, y, u, v) -> None:
        """`_collisions` after the tracker has grown, its loop compiled (``native.collisions``);
        the ids unique, as the engine's are (the loop refuses duplicates)."""
        hits, deferred, hop_sum, n_hops, hop_max, length_sum, n_lengths = native.collisions(
            ids, x, y, u, v, self.tracker, self.samples, self.length_x, self.near_bed, self.stokes_per_speed,
            _ANGLE_BINS_PER_DEGREE, STOKES_BINS, self.impact_hist, self.rebound_hist, self.stokes_hist)
        if not hits.shape[1]:
            return
        if deferred:  # a value at a bin edge: numpy's atan2 and log10 choose the bins, as in `_collisions`
            self._bin_hits(*hits)
        self.n_impacts += hits.shape[1]
        if n_hops:
            self.sum_hop += hop_sum
            self.max_hop = max(self.max_hop, hop_max)
            self.n_hops += n_hops
            self._hops_now[0] += hop_sum
            self._hops_now[1] += n_hops
        if n_lengths:
            self._hops_now[2] += length_sum
            self._hops_now[3] += n_lengths

    def record_contacts(self, contacts: int) -> None:
        self.sum_contacts += contacts
        self.contact_samples += 1

    def record_lid_contacts(self, contacts: int) -> None:
        """Add the grain-lid contacts that began in one interval (a total over the ranks)."""
        self.lid_contacts += int(contacts)

    # -- MPI ---------------------------------------------------------------------
    def reduced(self, comm) -> dict:
        """Results of all ranks (sums reduced over ``comm``; serial when ``comm`` is None)."""
        fields = {"count": self.count, "sum_u": self.sum_u, "sum_v": self.sum_v,
                  "impact_hist": self.impact_hist, "rebound_hist": self.rebound_hist,
                  "stokes_hist": self.stokes_hist}
        # q_s is summed over the ranks already; the other series are this rank's sums
        fields.update({f"series_{name}": np.asarray(self.series[name], dtype=float) for name in SERIES[1:]})
        scalars = np.array([self.sum_grains, self.n_impacts, self.sum_hop, self.n_hops])
        max_hop = self.max_hop
        if comm is not None:
            from mpi4py import MPI
            fields = {k: comm.allreduce(v, op=MPI.SUM) for k, v in fields.items()}
            scalars = comm.allreduce(scalars, op=MPI.SUM)
            max_hop = comm.allreduce(max_hop, op=MPI.MAX)
        fields["series_q_s"] = np.asarray(self.series["q_s"], dtype=float)
        return self._results(fields, scalars, max_hop)

    def _uncertainties(self, f: dict) -> dict:
        """Time averages of the measured phase with their batch-means standard errors
        (``coupling.driver.uncertainty``): q_s, u_p_mean, H_mean, hop_length_mean."""
        s = {name: f[f"series_{name}"] for name in SERIES}
        return {"q_s": batch_means(s["q_s"]),
                "u_p_mean": ratio_batch_means(s["u_moving_sum"], s["n_moving"]),
                "H_mean": ratio_batch_means(s["hop_sum"], s["hop_count"]),
                "hop_length_mean": ratio_batch_means(s["hop_length_sum"], s["hop_length_count"])}

    def _results(self, f: dict, scalars: np.ndarray, max_hop: float) -> dict:
        n = max(self.samples, 1)
        count = f["count"]
        bin_width = np.diff(self.edges)
        total = count.sum()
        with np.errstate(invalid="ignore", divide="ignore"):
            u_mean = np.where(count > 0, f["sum_u"] / np.maximum(count, 1), np.nan)
        q_mean = self.sum_q / n
        q_var = max(self.sum_q2 / n - q_mean ** 2, 0.0)

        uncertainty = self._uncertainties(f)

        def pdf(hist):
            s = hist.sum()
            return hist / (s * np.diff(ANGLE_BINS)) if s else hist * 0.0

        return {
            "samples": self.samples,
            "y": self.centres,
            "u_p": u_mean,
            "existence_pdf": count / (total * bin_width) if total else count * 0.0,
            "concentration": (self.sum_concentration / n) if self.sum_concentration is not None else None,
            "angle_bins": ANGLE_BINS,
            "impact_pdf": pdf(f["impact_hist"]),
            "rebound_pdf": pdf(f["rebound_hist"]),
            "n_impacts": int(scalars[1]),
            "H_mean": float(scalars[2] / scalars[3]) if scalars[3] else math.nan,
            "H_max": float(max_hop) if scalars[3] else math.nan,
            "n_hops": int(scalars[3]),
            "q_s": q_mean,
            "q_s_std": math.sqrt(q_var),
            "grain_contacts": (self.sum_contacts / self.contact_samples) if self.contact_samples else 0.0,
            "lid_contacts": self.lid_contacts,
            "mean_grains": float(scalars[0] / n),
            **self._stokes_quantiles(f["stokes_hist"]),
            "stokes_bins": STOKES_BINS,
            "stokes_hist": f["stokes_hist"],
            "n_hop_lengths": int(f["series_hop_length_count"].sum()),
            **self._flat_uncertainties(uncertainty),
            "uncertainty": uncertainty,
        }

    @staticmethod
    def _flat_uncertainties(uncertainty: dict) -> dict:
        """``u_p_mean``, ``hop_length_mean`` and every ``<key>_stderr`` as plain floats (nan when unknown)."""
        out = {key: uncertainty[key].mean for key in ("u_p_mean", "hop_length_mean")}
        for key, value in uncertainty.items():
            out[f"{key}_stderr"] = math.nan if value.stderr is None else value.stderr
        return out

    @staticmethod
    def _stokes_quantiles(hist: np.ndarray) -> dict:
        """Median and 10 and 90 % points of the impact Stokes numbers (nan without impacts)."""
        return {f"impact_stokes_{name}": 10.0 ** histogram_quantile(hist, STOKES_BINS, q)
                for name, q in (("p10", 0.1), ("median", 0.5), ("p90", 0.9))}

    # -- checkpoints -------------------------------------------------------------
    # plain-data state: arrays, then floats, then ints (``state_dict`` / ``load_state_dict``)
    _ARRAYS = ("edges", "count", "sum_u", "sum_v", "impact_hist", "rebound_hist", "stokes_hist", "_held")
    _FLOATS = ("area", "grain_volume", "near_bed", "length_x", "stokes_per_speed", "moving_speed", "sum_q",
               "sum_q2", "sum_hop", "max_hop", "sum_contacts", "sum_grains")
    _INTS = ("samples", "n_impacts", "n_hops", "contact_samples", "lid_contacts")
    _TRACKER = ("last_v", "last_u", "max_y", "seen", "last_sample", "last_x", "path_x")

    def state_dict(self) -> dict:
        """The sums so far as plain data (copies of arrays, Python floats and ints)."""
        out = {name: np.array(getattr(self, name)) for name in self._ARRAYS}
        out.update({name: float(getattr(self, name)) for name in self._FLOATS})
        out.update({name: int(getattr(self, name)) for name in self._INTS})
        out["sum_concentration"] = None if self.sum_concentration is None else np.array(self.sum_concentration)
        out["tracker"] = {name: np.array(getattr(self.tracker, name)) for name in self._TRACKER}
        out["series"] = {name: np.array(self.series[name], dtype=float) for name in SERIES}
        return out

    def load_state_dict(self, state: dict) -> None:
        """Continue from a ``state_dict`` (the keys it writes, no others)."""
        for name in self._ARRAYS:
            setattr(self, name, np.array(state[name]))
        for name in self._FLOATS:
            setattr(self, name, float(state[name]))
        for name in self._INTS:
            setattr(self, name, int(state[name]))
        concentration = state["sum_concentration"]
        self.sum_concentration = None if concentration is None else np.array(concentration)
        self.tracker = HopTracker(**{name: np.array(state["tracker"][name]) for name in self._TRACKER})
        self.series = {name: array("d", np.asarray(state["series"][name], dtype=float)) for name in SERIES}
