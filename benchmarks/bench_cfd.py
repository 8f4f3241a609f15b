"""Wall time of one FlowModel.advance step (not a test).

Run: .venv/bin/python benchmarks/bench_cfd.py [--nx 20] [--ny 64] [--steps 500] [--dt 1e-3] [--loops numpy]

``--loops numpy`` runs the numpy step where the compiled one of ``cfd.native`` would run
(one column, nx = 1, when it is built).
"""

import argparse
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from cfd.config import FlowConfig  # noqa: E402
from cfd.grid import Grid  # noqa: E402
from cfd.solver import FlowModel  # noqa: E402
from cfd.state import Sources  # noqa: E402


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--nx", type=int, default=20)
    parser.add_argument("--ny", type=int, default=64)
    parser.add_argument("--steps", type=int, default=500)
    parser.add_argument("--dt", type=float, default=1e-3)
    parser.add_argument("--loops", choices=("compiled", "numpy"), default="compiled")
    args = parser.parse_args()
    from cfd import native
    native.enabled = native.available and args.loops == "compiled"
    depth = 0.0385
    grid = Grid(length_x=0.2, nx=args.nx, depth=depth, ny=args.ny)
    model = FlowModel(grid, FlowConfig(slope=0.03, depth=depth))
    x, y = grid.x_centres[None, :], grid.y_centres[:, None]
    F = np.where(y < 0.2 * depth, -200.0 * (1 + 0.5 * np.sin(2 * np.pi * x / grid.length_x)), 0.0)
    z = np.zeros_like(F)
    src = Sources(F_x=F, F_y=-0.1 * F, S_k=0.01 * F, C=np.where(y < 0.2 * depth, 0.05, 0.0) + z)
    for _ in range(20):
        model.advance(args.dt, src)
    best = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        for _ in range(args.steps):
            model.advance(args.dt, src)
        best = min(best, (time.perf_counter() - t0) / args.steps)
    loops = "compiled" if native.enabled and args.nx == 1 else "numpy"
    print(f"nx x ny = {args.nx} x {args.ny}, dt = {args.dt} s, {loops} loops: {best * 1e3:.3f} ms per advance step "
          f"(best of 3 x {args.steps}); stable dt {model.stable_time_step():.2e} s")


if __name__ == "__main__":
    main()
