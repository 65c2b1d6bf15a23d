#!/usr/bin/env bash
# Installs what building and testing HPM needs on a fresh machine (idempotent).
# Rust itself comes from rustup; system packages come from apt when we are root.
set -euo pipefail

have() { command -v "$1" >/dev/null 2>&1; }

if ! rustup target list --installed | grep -q '^thumbv7em-none-eabihf$'; then
  echo "setup: adding Rust target thumbv7em-none-eabihf"
  rustup target add thumbv7em-none-eabihf
fi
for comp in rustfmt clippy; do
  if ! rustup component list --installed | grep -q "^${comp}"; then
    echo "setup: adding rustup component ${comp}"
    rustup component add "${comp}"
  fi
done

# qemu-system-arm runs the QEMU board's firmware in the end-to-end tests.
if ! have qemu-system-arm; then
  if [ "$(id -u)" = 0 ] && have apt-get; then
    echo "setup: installing qemu-system-arm"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends qemu-system-arm >/dev/null
  else
    echo "setup: qemu-system-arm missing and cannot install it (not root or no apt); QEMU tests will skip" >&2
  fi
fi
if have qemu-system-arm; then
  # The QEMU board (firmware/boards/qemu-mps2-an386) needs the mps2-an386 machine (QEMU >= 6.0).
  if ! qemu-system-arm -machine help | grep -q '^mps2-an386 '; then
    echo "setup: $(qemu-system-arm --version | head -n 1) has no mps2-an386 machine; the QEMU board test needs QEMU >= 6.0" >&2
    exit 1
  fi
elif [ -n "${CI:-}" ]; then
  # In CI the QEMU board test must run, not skip.
  echo "setup: CI needs qemu-system-arm for the QEMU board test" >&2
  exit 1
fi

# stress-ng keeps both cores busy while check.sh runs the end-to-end tests a second time.
if ! have stress-ng; then
  if [ "$(id -u)" = 0 ] && have apt-get; then
    echo "setup: installing stress-ng"
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends stress-ng >/dev/null
  else
    echo "setup: stress-ng missing and cannot install it (not root or no apt); the under-load step will skip" >&2
  fi
fi
