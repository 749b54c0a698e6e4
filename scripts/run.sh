#!/usr/bin/env bash
# The main job: write the Cranfield benchmark's STEP files and print the features of the assembly.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
out=${CADLOC_OUT:-out/cranfield}
mkdir -p "$out"
# the kernel's writer chatters on stderr: keep it in a log, show it only if writing fails
.venv/bin/cadloc cranfield --out "$out" >/dev/null 2>"$out/cranfield.log" || { cat "$out/cranfield.log" >&2; exit 1; }
exec .venv/bin/cadloc features "$out/cranfield_assembly.step" "$@"
