#!/usr/bin/env bash
# The main job: the HTTP service on the embedded default (SQLite under ~/.local/share/cadloc, or
# --data DIR), with the Cranfield benchmark assembly preloaded; docs at http://127.0.0.1:8000/docs.
set -euo pipefail
cd "$(dirname "$0")/.."
bash scripts/bootstrap.sh
exec .venv/bin/cadloc serve "$@"
