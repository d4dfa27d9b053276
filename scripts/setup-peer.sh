#!/usr/bin/env bash
# The optional comparison peer: installs SUNDIALS (Debian's libsundials-dev, about 140 packages
# with its MPI/PETSc dependencies), then rebuilds so that `sweep --ida-rtol ...` works.
set -euo pipefail
cd "$(dirname "$0")/.."
if ! dpkg-query -W -f='${Status}' libsundials-dev 2>/dev/null | grep -q "install ok installed"; then
  sudo=""
  [ "$(id -u)" -ne 0 ] && sudo="sudo"
  export DEBIAN_FRONTEND=noninteractive
  $sudo apt-get install -y --no-install-recommends libsundials-dev >/dev/null ||
    { $sudo apt-get update >/dev/null && $sudo apt-get install -y --no-install-recommends libsundials-dev >/dev/null; }
fi
bash scripts/setup.sh
