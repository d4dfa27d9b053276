#!/usr/bin/env bash
# Installs what is missing (Debian 12 packages), configures and builds Stagger into build/.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-packages cmake g++ make libeigen3-dev libzmq3-dev cppzmq-dev libprotobuf-dev protobuf-compiler \
  libcli11-dev libgtest-dev libgmock-dev libbenchmark-dev gnuplot-nox python3
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j2
