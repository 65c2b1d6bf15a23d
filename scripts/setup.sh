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

# pyarrow and numpy: the outside reader (scripts/check_dataset.py) that the dataset tests
# open recorded datasets with. Debian 12 packages no pyarrow, so it comes from PyPI by pip;
# pip itself (python3-pip) comes from apt when it is missing, as on a fresh Debian.
have_pip() { have python3 && python3 -m pip --version >/dev/null 2>&1; }
if ! python3 -c 'import pyarrow, numpy' >/dev/null 2>&1; then
  if ! have_pip; then
    if [ "$(id -u)" = 0 ] && have apt-get; then
      echo "setup: installing python3 and python3-pip (apt)"
      apt-get update -qq
      DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends python3 python3-pip >/dev/null
    else
      echo "setup: python3 -m pip missing and cannot install python3-pip (not root or no apt)" >&2
    fi
  fi
  if have_pip; then
    echo "setup: installing pyarrow and numpy (pip)"
    # A distribution's own python refuses plain `pip install` (PEP 668) unless told.
    python3 -m pip install --quiet --disable-pip-version-check 'pyarrow>=14' numpy 2>/dev/null \
      || python3 -m pip install --quiet --disable-pip-version-check --break-system-packages 'pyarrow>=14' numpy
  fi
fi
if ! python3 -c 'import pyarrow, numpy' >/dev/null 2>&1; then
  if [ -n "${CI:-}" ]; then
    echo "setup: CI needs python3 with pyarrow and numpy for the outside-reader dataset test" >&2
    exit 1
  fi
  echo "setup: python3 with pyarrow and numpy missing; the outside-reader dataset tests will skip" >&2
fi
