#!/usr/bin/env bash
# The main job: write the Cranfield benchmark's STEP files and print the features of the assembly.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
out=${CADLOC_OUT:-out/cranfield}
.venv/bin/cadloc cranfield --out "$out" >/dev/null
exec .venv/bin/cadloc features "$out/cranfield_assembly.step" "$@"
