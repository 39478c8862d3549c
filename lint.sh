#!/usr/bin/env bash
# The code-standard gates, exactly as CI (.ci/run) runs them before ./test.sh: rustfmt finds no
# difference, clippy no warning, and every benchmark builds. Clippy runs with --release so that it
# shares the build scripts and proc-macros of ./test.sh's release build in the same target folder.
set -euo pipefail
cd "$(dirname "$0")"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-${XDG_CACHE_HOME:-$HOME/.cache}/udmp-rov/target}"

# The toolchain's own components (rustup adds them from its distribution server when missing).
for c in rustfmt clippy; do
  rustup component list --installed | grep -q "^$c-" || rustup component add "$c"
done

cargo fmt --all --check
cargo clippy --workspace --all-targets --release -- -D warnings
# Clippy type-checks the benchmarks; `cargo test` never builds them. Build and link them here, so that
# a benchmark cannot stop building unnoticed.
cargo bench --workspace --bench '*' --no-run
