#!/usr/bin/env bash
# Installs what is missing (Debian 12 packages; chromium for the browser tests of report.html), configures and
# builds Stagger into build/. npm, where it is installed, fetches uPlot for report.html (report/package-lock.json).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-packages cmake g++ make libeigen3-dev libzmq3-dev cppzmq-dev libprotobuf-dev protobuf-compiler \
  libcli11-dev libgtest-dev libgmock-dev libbenchmark-dev gnuplot-nox python3 chromium
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j2
