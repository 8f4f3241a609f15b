"""One grain over the fixed bed of S1, released many times: how the drag integration and the
coupling interval move its hops, free of the supply controller and of other grains.

The flow is S1's, imposed as the rough-wall log law (``coupling.flow = "log_law"``, one-way),
with the turbulent fluctuations on. A single mobile grain is put ``--releases`` times at a
random point 1.5 d above the crest with velocity (0.8, -0.2, 0) m/s (a saltating grain's,
S1) and followed for ``--duration`` s: it lands, rebounds and hops on. Printed: the mean,
over the releases, of the grain's height above the crest averaged from 10 ms after release
to the end, with its standard error across releases, and the same for its streamwise
velocity. The releases start from the same points in every run (a fixed generator), so two
runs can be compared release by release (``--paired``: the per-release means of another
run, saved with ``--save``).

It isolates the grain side of an interval: the drag held over it (``coupling.
drag_integration``) and its length (``coupling.interval``). Used for README "Drag over an
interval"::

    PYTHONPATH=$PWD python scripts/single_grain_hops.py --integration explicit --save /tmp/explicit.npy
    PYTHONPATH=$PWD python scripts/single_grain_hops.py --integration implicit --paired /tmp/explicit.npy
    PYTHONPATH=$PWD python scripts/single_grain_hops.py --stiffen 10 --paired /tmp/implicit.npy

(``--stiffen``: README "Contact stiffness", the contact mechanics of one grain on the bed
without the flow's feedback or other grains.)

(1000 releases of 0.2 s: 200 000 intervals, about 12 minutes each on this machine beside one
other such run.) Everything here is the package's public API except the grain put in place
through the engine's arrays (``Liggghts.atom_array``, as ``tests/test_stiffness.py`` does) and
the coupler's state that moving it invalidates (``Coupler.needs_setup``, the velocity memory
``Coupler.non_drag.seen``).
"""

from __future__ import annotations

import argparse
import logging
import math
import tempfile
from pathlib import Path

import numpy as np

from coupling.coupler.coupler import Coupler
from coupling.driver.guards import stiffened
from coupling.engine.bed import MOBILE_TYPE
from coupling.engine.liggghts import Liggghts
from coupling.tools.common import resolve_case

RELEASE_HEIGHT = 1.5  # above the crest [d]
RELEASE_VELOCITY = (0.8, -0.2, 0.0)  # [m/s]
SKIP = 0.01  # [s] after release left out of the averages
SAMPLE = 1.0e-3  # [s] between samples (a whole number of intervals)


def hops(integration: str, interval: float, releases: int, duration: float, seed: int = 5,
         stiffen: float = 1.0):
    """Per release: the grain's mean height above the crest [m] and mean streamwise velocity
    [m/s] from ``SKIP`` to ``duration`` after release; shape (releases, 2). ``stiffen``:
    Young's modulus times that factor, with the DEM step that keeps the steps per contact
    (``coupling.driver.guards.stiffened``)."""
    case = resolve_case("S1").replace(coupling={"flow": "log_law", "two_way": False, "interval": interval,
                                                "drag_integration": integration})
    if stiffen != 1.0:
        case = stiffened(case, stiffen)
    every = int(round(SAMPLE / interval))
    if abs(every * interval - SAMPLE) > 1e-12:
        raise SystemExit(f"--interval must divide {SAMPLE} s")
    rng = np.random.default_rng(seed)
    out = np.empty((releases, 2))
    with tempfile.TemporaryDirectory(prefix="bedload-hops-") as tmp, \
            Liggghts(Path(tmp) / "log.liggghts") as lmp, Coupler(case, lmp) as c:
        d, crest = case.particles.diameter, c.bed_facts.crest_level
        c.add_grains(1)
        c.step()

        def row() -> int:
            return int(np.flatnonzero(lmp.atom_array("type") == MOBILE_TYPE)[0])

        for r in range(releases):
            x, z = rng.uniform(0.0, case.domain.length_x), rng.uniform(0.0, case.domain.width)
            i = row()
            lmp.atom_array("x")[i] = (x, crest + RELEASE_HEIGHT * d, z)
            lmp.atom_array("v")[i] = RELEASE_VELOCITY
            lmp.atom_array("omega")[i] = 0.0
            lmp.fix_array("drag")[i] = 0.0
            c.needs_setup = True            # the grain was moved: the engine sets up again
            c.non_drag.seen[:] = -1         # and its velocity memory starts afresh
            heights, speeds = [], []
            for k in range(int(round(duration / interval))):
                c.step()
                t = (k + 1) * interval
                if (k + 1) % every == 0 and t > SKIP + 1e-12:
                    i = row()
                    heights.append(lmp.atom_array("x")[i, 1] - crest)
                    speeds.append(lmp.atom_array("v")[i, 0])
            out[r] = np.mean(heights), np.mean(speeds)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--integration", choices=("implicit", "explicit"), default="implicit")
    ap.add_argument("--interval", type=float, default=1.0e-3, help="coupling interval [s] (divides 1 ms)")
    ap.add_argument("--releases", type=int, default=1000)
    ap.add_argument("--duration", type=float, default=0.2, help="time followed per release [s]")
    ap.add_argument("--stiffen", type=float, default=1.0, metavar="FACTOR",
                    help="Young's modulus times FACTOR (> 0), the DEM step shortened by FACTOR^(2/5)")
    ap.add_argument("--save", help="write the per-release means (.npy)")
    ap.add_argument("--paired", help="per-release means of another run (.npy) to compare with")
    args = ap.parse_args(argv)
    if not args.stiffen > 0.0:
        ap.error(f"--stiffen {args.stiffen} is not allowed: must be > 0")
    logging.basicConfig(level=logging.ERROR)
    a = hops(args.integration, args.interval, args.releases, args.duration, stiffen=args.stiffen)
    n = len(a)
    stiffness = f", E x {args.stiffen:g}" if args.stiffen != 1.0 else ""
    print(f"{args.integration}{stiffness}, interval {args.interval:g} s, {n} releases of {args.duration:g} s: "
          f"mean height {1e3 * a[:, 0].mean():.3f} +- {1e3 * a[:, 0].std(ddof=1) / math.sqrt(n):.3f} mm, "
          f"mean u {a[:, 1].mean():.4f} +- {a[:, 1].std(ddof=1) / math.sqrt(n):.4f} m/s")
    if args.save:
        np.save(args.save, a)
    if args.paired:
        b = np.load(args.paired)
        diff = a[:, 0] - b[:, 0]
        print(f"paired: this minus {args.paired}: {1e3 * diff.mean():+.3f} +- "
              f"{1e3 * diff.std(ddof=1) / math.sqrt(n):.3f} mm")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
