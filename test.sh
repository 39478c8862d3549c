#!/usr/bin/env bash
# The README's test command: sets up what the test suite needs, then runs it.
#
#   ./test.sh                      # the whole suite: cargo test --workspace --release
#   ./test.sh --test server link:: # extra arguments go to cargo test (keep the workspace selection:
#                                  # `-p CRATE` unifies other features and rebuilds zenoh)
#
# Each step installs only what is missing or changed, so a second run installs nothing:
# - Debian packages (as root; otherwise it prints the apt-get command and stops): chromium for the
#   console's end-to-end test, and nodejs/npm, python3-venv or jq only if they are missing;
# - web-console/node_modules by `npm ci` when web-console/package-lock.json changed (stamp in
#   node_modules/);
# - a Python virtual environment with tests/requirements.txt at $CACHE/venv, rebuilt when that
#   file changed (never the system Python); the tests find it through UDMP_PYTHON.
# Cargo builds into $CARGO_TARGET_DIR, by default $CACHE/target outside the clone, so that later
# runs (and other clones) stay incremental.
set -euo pipefail
cd "$(dirname "$0")"

CACHE="${XDG_CACHE_HOME:-$HOME/.cache}/udmp-rov"
export CARGO_TARGET_DIR="${CARGO_TARGET_DIR:-$CACHE/target}"
mkdir -p "$CARGO_TARGET_DIR"

# 1. Debian packages.
apt=()
if [ -z "${CHROMIUM:-}" ] && [ ! -x /usr/bin/chromium ]; then apt+=(chromium); fi
if ! command -v node >/dev/null || ! command -v npm >/dev/null; then apt+=(nodejs npm); fi
if ! python3 -c 'import ensurepip, venv' 2>/dev/null; then apt+=(python3 python3-venv); fi
if ! command -v jq >/dev/null; then apt+=(jq); fi  # the README's API examples pick ids out with jq
if [ "${#apt[@]}" -gt 0 ]; then
  if [ "$(id -u)" -ne 0 ]; then
    echo "test.sh: missing ${apt[*]}; run: sudo apt-get update && sudo apt-get install -y ${apt[*]}" >&2
    exit 1
  fi
  echo "test.sh: installing Debian packages: ${apt[*]}"
  apt-get update -qq
  DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${apt[@]}"
fi

# 2. The console's node modules (playwright-core drives Debian's chromium; three.js).
lock_hash="$(sha256sum web-console/package-lock.json | cut -d' ' -f1)"
npm_stamp=web-console/node_modules/.udmp-package-lock.sha256
if [ "$(cat "$npm_stamp" 2>/dev/null || true)" != "$lock_hash" ]; then
  echo "test.sh: npm ci in web-console/ (package-lock.json is new or changed)"
  npm ci --prefix web-console --no-audit --no-fund
  echo "$lock_hash" >"$npm_stamp"
fi

# 3. The Python tools, in a virtual environment of their own.
venv="$CACHE/venv"
req=tests/requirements.txt
req_hash="$(sha256sum "$req" | cut -d' ' -f1)"
if [ "$(cat "$venv/.requirements.sha256" 2>/dev/null || true)" != "$req_hash" ] || ! "$venv/bin/python" -c '' 2>/dev/null; then
  echo "test.sh: Python virtual environment $venv from $req"
  python3 -m venv --clear "$venv"
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r "$req"
  echo "$req_hash" >"$venv/.requirements.sha256"
fi
export UDMP_PYTHON="$venv/bin/python"
export PATH="$venv/bin:$PATH"

# 4. The suite.
echo "test.sh: set up (CARGO_TARGET_DIR=$CARGO_TARGET_DIR, UDMP_PYTHON=$UDMP_PYTHON); cargo test --workspace --release $*"
exec cargo test --workspace --release "$@"
