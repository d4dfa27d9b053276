#!/usr/bin/env bash
# Installs what is missing (Debian 12 packages; chromium for the browser tests of report.html; GNU parallel for the
# test of sweep --write-jobs, docs/scaling.md; pybind11, Python's headers, numpy, pytest, protobuf, pyzmq and
# matplotlib for the Python module, the constraint module written in Python and their tests, all for Debian's
# /usr/bin/python3), configures and builds Stagger into build/. npm, where it is installed, fetches uPlot for
# report.html (report/package-lock.json).
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-packages cmake g++ make libeigen3-dev libzmq3-dev cppzmq-dev libprotobuf-dev protobuf-compiler \
  libcli11-dev libgtest-dev libgmock-dev libbenchmark-dev gnuplot-nox parallel python3 chromium \
  python3-dev pybind11-dev python3-numpy python3-pytest python3-protobuf python3-zmq python3-matplotlib
cmake -S . -B build -DCMAKE_BUILD_TYPE=Release >/dev/null
cmake --build build -j2
