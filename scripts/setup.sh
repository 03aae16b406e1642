#!/usr/bin/env bash
# Everything kviz needs on a fresh Debian machine with Python >= 3.11, installed once:
# system libraries (apt, when root), a virtual environment in .venv, the Python packages.
# Idempotent: a second run checks and returns in about a second.
set -euo pipefail
cd "$(dirname "$0")/.."

VENV=.venv
PYTHON=${PYTHON:-python3}
REQUIRED_DEBS=(libusb-1.0-0)          # open3d and pyusb load libusb-1.0.so.0
# software Vulkan for headless viewer screenshots; a browser for the web viewer test
OPTIONAL_DEBS=(mesa-vulkan-drivers chromium)

missing_debs() {
  local pkg
  for pkg in "$@"; do
    dpkg-query -W -f='${Status}' "$pkg" 2>/dev/null | grep -q "install ok installed" || echo "$pkg"
  done
}

install_debs() {
  local missing
  missing=$(missing_debs "${REQUIRED_DEBS[@]}" "${OPTIONAL_DEBS[@]}")
  [ -z "$missing" ] && return 0
  if ! command -v dpkg-query >/dev/null; then
    echo "kviz setup: not a Debian system; install the equivalents of: $missing" >&2
    return 0
  fi
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "kviz setup: apt-get install $missing"
    apt-get update -qq
    # shellcheck disable=SC2086
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $missing >/dev/null
  else
    local still
    still=$(missing_debs "${REQUIRED_DEBS[@]}")
    if [ -n "$still" ]; then
      echo "kviz setup: missing system packages; run: sudo apt-get install $missing" >&2
      exit 1
    fi
    echo "kviz setup: for headless screenshots and the browser test also run:" \
      "sudo apt-get install $missing" >&2
  fi
}

check_python() {
  if ! "$PYTHON" -c 'import sys; sys.exit(sys.version_info < (3, 11))' 2>/dev/null; then
    echo "kviz setup: needs Python >= 3.11 as '$PYTHON' (set PYTHON=... to choose another)" >&2
    exit 1
  fi
}

install_python_packages() {
  [ -x "$VENV/bin/python" ] || "$PYTHON" -m venv "$VENV"
  local stamp="$VENV/.kviz-installed" want
  want=$(sha256sum pyproject.toml | cut -d' ' -f1)
  if [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    return 0
  fi
  echo "kviz setup: installing Python packages into $VENV (about a minute the first time)"
  "$VENV/bin/python" -m pip install --quiet --upgrade pip
  "$VENV/bin/python" -m pip install --quiet -e ".[test]"
  echo "$want" > "$stamp"
}

install_debs
check_python
install_python_packages
