#!/usr/bin/env bash
# Install swmctl on a fresh Debian machine: the GL libraries MuJoCo renders with and headless Chromium
# for the report test (when root and missing), the CPU build of torch, then the package with its test extras.
set -euo pipefail
cd "$(dirname "$0")/.."

if command -v apt-get >/dev/null 2>&1 && [ "$(id -u)" = 0 ]; then
  need=""
  for pkg in libegl1 libgl1-mesa-dri libosmesa6; do
    dpkg -s "$pkg" >/dev/null 2>&1 || need="$need $pkg"
  done
  if [ -n "$need" ]; then
    apt-get update -qq
    DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends $need
  fi
  # headless Chromium for the report's browser test (tests/test_report.py skips without it); a
  # failed install must not fail the set-up
  if ! command -v chromium >/dev/null 2>&1; then
    { apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq --no-install-recommends chromium; } \
      || echo "chromium not installed: the report's browser test will be skipped"
  fi
fi

python -m pip install -q torch==2.13.0  # the CPU wheel, before anything can ask for a CUDA build
python -m pip install -q -e ".[dev]"
