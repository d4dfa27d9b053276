#!/usr/bin/env bash
# The optional comparison peer: installs SUNDIALS (Debian's libsundials-dev, about 140 packages
# with its MPI/PETSc dependencies), then rebuilds so that `sweep --ida-rtol ...` works.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/install-packages libsundials-dev
bash scripts/setup.sh
