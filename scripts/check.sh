#!/usr/bin/env bash
# The test command: everything CI checks, in the order a developer wants to hear about it.
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n==> %s\n' "$*"; }

step "setup"
scripts/setup.sh

step "rustfmt"
cargo fmt --all -- --check

step "clippy (-D warnings)"
cargo clippy --workspace --all-targets --locked -- -D warnings

step "no_std crates for thumbv7em-none-eabihf"
cargo build --locked -p hpm-protocol -p hpm-firmware -p hpm-sim-board --target thumbv7em-none-eabihf

if [ -x scripts/build-boards.sh ]; then
  step "board binaries"
  scripts/build-boards.sh
fi

step "workspace tests"
cargo test --workspace --locked --no-fail-fast

# The end-to-end tests (lockstep rig in process and over ptys, the hil-mock process, QEMU, the
# demo smoke run and its reproduction check) once more with both cores busy: host and rig must
# not wait on each other, and no verdict may depend on the machine's speed.
if command -v stress-ng >/dev/null 2>&1; then
  step "end-to-end tests under load (stress-ng on every core)"
  stress-ng --cpu "$(nproc)" --timeout 2400s --quiet &
  hog=$!
  trap 'kill "$hog" 2>/dev/null || true' EXIT
  timeout 2400 cargo test --locked --no-fail-fast -p hpm-host \
    --test lockstep_stall --test rig_e2e --test rig_record --test pty_subprocess --test demo_smoke
  timeout 1200 cargo test --locked --no-fail-fast -p hpm-tests --test qemu_board
  kill "$hog" 2>/dev/null || true
  trap - EXIT
else
  echo "check: stress-ng not installed; the under-load step was skipped" >&2
fi

step "Foxglove live view (hpm-host feature foxglove)"
cargo clippy -p hpm-host --features foxglove --all-targets --locked -- -D warnings
cargo test -p hpm-host --features foxglove --locked --test live_foxglove

if [ -x scripts/fuzz.sh ]; then
  step "bounded fuzz run of the frame decoder"
  scripts/fuzz.sh
fi
