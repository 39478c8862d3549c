#!/usr/bin/env bash
# Times the whole UDMP learn in Rust (`occ-server learn`) and the same pipeline in the Python stack a
# user would otherwise pick (scikit-learn + gmr + movement_primitives, installed from PyPI into a
# private virtual environment), on the same demonstration file, in one run; prints both and the ratio.
#
# Usage: bench/compare_python.sh [DEMOS.json]   (default: a fresh seeded set of 6 demos at 100 Hz,
#        about 1000 samples each)
set -euo pipefail
cd "$(dirname "$0")/.."
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$HOME/.cache/udmp-rov/target}"
VENV="${UDMP_PY_VENV:-$HOME/.cache/udmp-rov/pyvenv}"
WORK="$(mktemp -d)"
trap 'rm -rf "$WORK"' EXIT

if [ ! -x "$VENV/bin/python" ]; then
  python3 -m venv "$VENV"
fi
"$VENV/bin/pip" install --quiet --disable-pip-version-check scikit-learn gmr movement_primitives pytransform3d scipy

# The whole workspace with its examples: the same feature set as `cargo test --workspace --release`,
# so this reuses that build instead of rebuilding zenoh for a narrower selection.
cargo build --release --quiet --workspace --bins --examples
BIN="$CARGO_TARGET_DIR/release/occ-server"

DEMOS="${1:-}"
if [ -z "$DEMOS" ]; then
  DEMOS="$WORK/demos.json"
  "$BIN" sample-demos --seed 1 --rate 100 --out "$DEMOS" >/dev/null
fi

# Rust: the report's timings_ms.total (learn only, file reading excluded); best of 5.
RUST_MS=""
for i in 1 2 3 4 5; do
  "$BIN" learn --demos "$DEMOS" --method udmp --out "$WORK/skill.json" --report "$WORK/report.json" >/dev/null
  ms=$("$VENV/bin/python" -c 'import json,sys; print(json.load(open(sys.argv[1]))["timings_ms"]["total"])' "$WORK/report.json")
  RUST_MS=$("$VENV/bin/python" -c 'import sys; a=sys.argv[1]; b=float(sys.argv[2]); print(b if a=="" else min(float(a),b))' "$RUST_MS" "$ms")
done

PY_LINE=$("$VENV/bin/python" bench/compare_python.py "$DEMOS" --repeat 1)
PY_MS=$(echo "$PY_LINE" | awk '{print $2}')

"$VENV/bin/python" - "$RUST_MS" "$PY_MS" "$PY_LINE" "$DEMOS" <<'PY'
import sys, json
rust, py, line, demos = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3], sys.argv[4]
n = [len(d["t"]) for d in json.load(open(demos))["demonstrations"]]
print(f"demonstrations: {len(n)} ({min(n)}-{max(n)} samples each)")
print(f"rust   (occ-server learn, udmp, kmax 20, 8 EM runs pooled): {rust:10.1f} ms")
print(f"python (sklearn BIC sweeps + gmr + movement_primitives CartesianDMP): {py:10.1f} ms   [{line}]")
print(f"ratio python / rust: {py / rust:.1f}x")
PY
