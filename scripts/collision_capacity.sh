#!/usr/bin/env bash
# Transport capacity of the collision model at flume condition S1, and its sensitivity to
# the contact parameters (README, "Sediment supply"). Usage: scripts/collision_capacity.sh OUT
# Runs three variants one after the other (spin-up to the controller's verdict, 3 s measured):
#   base  - the defaults
#   slick - e = 0.95, mu = 0.2
#   stiff - E = 50 MPa, dem.timestep = 1e-5 s
# The README's table was made with the defaults of the code before issue 12 (e = 0.8, mu = 0.4,
# E = 5 MPa, the settled bed, the reference drag law); base now runs today's defaults (immersed
# contacts, the random dense bed, E = 50 MPa), so it no longer reproduces that row.
set -euo pipefail
out=${1:?usage: $0 OUT}
here=$(cd "$(dirname "$0")/.." && pwd)
bedload="$here/.venv/bin/bedload"
mkdir -p "$out"
write_case() {  # name, extra [particles] lines, extra tables
  cat > "$out/S1-$1.toml" <<TOML
name = "S1-$1"
description = "flume case S1, collision model, contact variant $1"

[flow]
slope = 0.03
depth = 0.0385

[particles]
diameter = 0.005
density = 2600.0
model = "collision"
$2

[supply]
q_s = 5.21e-4
$3
TOML
}
write_case base "" ""
write_case slick $'restitution = 0.95\nfriction = 0.2' ""
write_case stiff "youngs_modulus = 5.0e7" $'\n[dem]\ntimestep = 1.0e-5'
for v in base slick stiff; do
  "$bedload" run "$out/S1-$v.toml" --sim-time 3 --out "$out/$v" --json --force > "$out/$v.json"
done
"$here/.venv/bin/python" - "$out" <<'PY'
import json, sys
from pathlib import Path
import h5py
import numpy as np

out = Path(sys.argv[1])
print(f"{'variant':8}{'grains':>8}{'q_s/supply':>12}{'median y/d':>12}{'mean u_p':>10}{'at rest':>9}{'in holes':>10}")
for v in ("base", "slick", "stiff"):
    summary = json.loads((out / f"{v}.json").read_text().strip().splitlines()[-1])
    with h5py.File(out / v / "run.h5", "r") as f:
        snaps = f["snapshots/particles"]
        last = sorted(snaps)[-5:]
        y = np.concatenate([snaps[k]["y"][:] for k in last]) / summary.get("diameter", 0.005)
        u = np.concatenate([snaps[k]["u"][:] for k in last])
    print(f"{v:8}{summary['n_mobile']:>8}{summary['q_s'] / summary['q_s_target']:>12.2f}{np.median(y):>12.2f}"
          f"{u.mean():>10.2f}{np.mean(np.abs(u) < 0.05):>9.0%}{np.mean(y < -0.1):>10.0%}")
PY
