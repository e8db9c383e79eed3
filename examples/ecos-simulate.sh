#!/usr/bin/env bash
# `ecos simulate`, the C++ command-line engine inside the ecospy wheel, on the controller FMU
# alone and on the controller + plant system exported as .ssp: one trial each (3600 steps of
# 1/244 s). ecos writes its CSV files into the current folder, so this runs in OUT.
#
# Usage (from the repository, after `make test` or `pip install -e '.[test]'`):
#   examples/ecos-simulate.sh [OUT]          # OUT defaults to build/ecos
# Writes OUT/LearningImpedanceController.csv, OUT/system.ssp and OUT/system.csv.
set -euo pipefail
REPO=$(pwd)
VENV=$(cd "${VENV:-.venv}" && pwd)
OUT=${1:-build/ecos}
mkdir -p "$OUT"
OUT=$(cd "$OUT" && pwd)
# ecos links against libtbb.so.12: the PyPI wheel `tbb` puts it in the venv's lib/
export LD_LIBRARY_PATH="$VENV/lib${LD_LIBRARY_PATH:+:$LD_LIBRARY_PATH}"
# the wheel ships the executable without its executable bit: copy it
ECOS_DIR=$("$VENV/bin/python" -c "import importlib.util as u; print(u.find_spec('ecospy').submodule_search_locations[0])")
cp "$ECOS_DIR/binaries/ecos" "$OUT/ecos" && chmod +x "$OUT/ecos"

"$VENV/bin/lic" build --build-dir build
"$VENV/bin/lic" export-ssp --out "$OUT/system.ssp"
STOP=14.754098360655737      # 3600 / 244 s: one trial
STEP=0.004098360655737705    # 1 / 244 s
cd "$OUT"
# one FMU alone, its default experiment; writes LearningImpedanceController.csv
./ecos simulate --path "$REPO/build/LearningImpedanceController.fmu" --stopTime $STOP --stepSize $STEP
# controller + plant from the .ssp, with the scenario's parameter set; writes system.csv
./ecos simulate --path system.ssp --stopTime $STOP --stepSize $STEP --parameterSet paper-experiment
echo "wrote $OUT/LearningImpedanceController.csv and $OUT/system.csv"
