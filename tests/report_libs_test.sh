#!/usr/bin/env bash
# scripts/report-libs never fails the build (docs/decisions.md 34): without npm on PATH, and with npm but a
# registry that refuses (127.0.0.1:9), it exits 0, leaves no library and says why; report/embed.cmake then
# embeds the page's own files only, and report.html draws its own SVG plots.
# Usage: tests/report_libs_test.sh SOURCE_DIR
set -euo pipefail
src=$1
d=$(mktemp -d)
trap 'rm -rf "$d"' EXIT
mkdir "$d/bin"
for c in bash mkdir rm cp sed head timeout; do ln -s "$(command -v "$c")" "$d/bin/$c"; done
env PATH="$d/bin" bash "$src/scripts/report-libs" "$src/report" "$d/no-npm" on
grep -q "npm not found" "$d/no-npm/stamp" || { echo "FAIL: stamp says: $(cat "$d/no-npm/stamp")"; exit 1; }
[ ! -e "$d/no-npm/lib" ] || { echo "FAIL: a library without npm"; exit 1; }
cmake -DREPORT_DIR="$src/report" -DLIBS_DIR="$d/no-npm" -DOUT="$d/assets.cpp" -P "$src/report/embed.cmake"
grep -q '"run_report.js"' "$d/assets.cpp" || { echo "FAIL: the page's script is not embedded"; exit 1; }
if grep -q '"uPlot' "$d/assets.cpp"; then echo "FAIL: uPlot embedded without npm"; exit 1; fi
if command -v npm >/dev/null 2>&1; then
  start=$(date +%s)
  env npm_config_registry=http://127.0.0.1:9/ npm_config_cache="$d/cache" bash "$src/scripts/report-libs" "$src/report" "$d/offline" on
  grep -q "npm ci failed" "$d/offline/stamp" || { echo "FAIL: offline stamp says: $(cat "$d/offline/stamp")"; exit 1; }
  [ ! -e "$d/offline/lib" ] || { echo "FAIL: a library from a registry that refused"; exit 1; }
  echo "report-libs: offline npm gave up after $(( $(date +%s) - start )) s"
fi
echo "report-libs: without npm and with npm offline the build goes on, with the page's own plots"
