"""Wall time of one ParticleStatistics.record call (not a test).

A sample like the default case's: 130 mobile grains (ids as LIGGGHTS gives them, int32),
most hopping over the bed with periods of 8 to 20 samples (about 10 bed collisions per
call), a few at rest in the bed; the per-call time is the best of ``--repeat`` passes over
``--samples`` consecutive samples (after one pass to warm up), with the loops that
``BEDLOAD_KERNELS`` chooses.

Run: BEDLOAD_KERNELS=numpy .venv/bin/python benchmarks/bench_statistics.py [--grains 130] [--samples 400]
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from coupling.driver.statistics import ParticleStatistics  # noqa: E402
from coupling.kernels import native  # noqa: E402

LENGTH_X = 0.1  # [m]


def samples(grains: int, count: int, seed: int = 1) -> list[tuple]:
    """``count`` consecutive samples (ids, x, y, u, v) of hopping and resting grains."""
    rng = np.random.default_rng(seed)
    ids = np.sort(rng.choice(np.arange(1, 10 * grains), grains, replace=False)).astype(np.int32)
    period = rng.integers(8, 21, grains).astype(float)  # samples per hop
    phase = rng.uniform(0.0, 1.0, grains)
    height = rng.uniform(0.001, 0.006, grains)
    speed = rng.uniform(0.2, 0.8, grains)
    resting = rng.uniform(0.0, 1.0, grains) < 0.1
    out = []
    for k in range(count):
        s = (k / period + phase) % 1.0  # fraction of the hop flown
        y = 0.0005 + height * np.sin(np.pi * s)
        v = height * np.pi / period * np.cos(np.pi * s) / 1e-3
        u = speed * (1.0 + 0.1 * rng.normal(size=grains))
        x = (speed * k * 1e-3 + 0.37 * np.arange(grains)) % LENGTH_X
        y[resting], u[resting], v[resting] = -0.002, 0.0, 0.0
        out.append((ids, x, y, u, v))
    return out


def statistics() -> ParticleStatistics:
    return ParticleStatistics(depth=0.04, y_low=-0.0025, bin_width=0.0005, area=0.01, grain_volume=6.5e-8,
                              near_bed=0.004, length_x=LENGTH_X, stokes_per_speed=1444.4, moving_speed=0.01)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--grains", type=int, default=130)
    parser.add_argument("--samples", type=int, default=400)
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args()
    data = samples(args.grains, args.samples)
    concentration = np.linspace(0.0, 0.01, 64)  # the run passes the x-averaged profile too
    best = np.inf
    for _ in range(args.repeat + 1):
        stats = statistics()
        t0 = time.perf_counter()
        for ids, x, y, u, v in data:
            stats.record(ids, x, y, u, v, q_s=1e-4, concentration_profile=concentration)
        best = min(best, (time.perf_counter() - t0) / args.samples)
    print(f"{native.kernels()} loops, {args.grains} grains: {best * 1e3:.4f} ms per record "
          f"(best of {args.repeat} x {args.samples}; {stats.n_impacts / args.samples:.1f} bed collisions "
          f"per call)")


if __name__ == "__main__":
    main()
