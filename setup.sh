#!/usr/bin/env bash
# One command from a fresh machine (Python >= 3.10, pip, gcc) to a working sdfprep:
#   1. the system library open3d needs (Debian/Ubuntu: libusb-1.0-0),
#   2. a virtual environment at .venv/ with sdfprep and its test extras,
#   3. the embedded demo, so you see the engine work end to end.
# Set SDFPREP_SKIP_DEMO=1 to only install.
set -euo pipefail
cd "$(dirname "$0")"

have_libusb() { ldconfig -p 2>/dev/null | grep -q 'libusb-1.0.so.0'; }
if ! have_libusb; then
    if command -v apt-get >/dev/null 2>&1; then
        SUDO=""
        [ "$(id -u)" -ne 0 ] && SUDO="sudo"
        echo "[setup] installing libusb-1.0-0 (needed by open3d)"
        $SUDO apt-get update -qq
        DEBIAN_FRONTEND=noninteractive $SUDO apt-get install -y -qq libusb-1.0-0 >/dev/null
    else
        echo "[setup] open3d needs the system library libusb-1.0; install it with your package manager" >&2
        exit 1
    fi
fi

PYTHON=${PYTHON:-python3}
[ -x .venv/bin/python ] || "$PYTHON" -m venv .venv
.venv/bin/python -m pip install -q --upgrade pip
.venv/bin/python -m pip install -q -e '.[dev]'

if [ "${SDFPREP_SKIP_DEMO:-0}" != "1" ]; then
    .venv/bin/sdfprep demo --out demo_out
fi
