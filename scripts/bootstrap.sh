#!/usr/bin/env bash
# Create or reuse .venv and install cadloc with its test dependencies; safe to run again.
# Run as root, it also installs the system libraries the kernel's wheels need and Debian's chromium
# (the real browser the docs and viewer tests drive through playwright; no browser download), and curl
# and jq, which docs/walkthrough.md uses (its test runs it verbatim).
set -euo pipefail
cd "$(dirname "$0")/.."

need_sys=(libgl1 libglu1-mesa libxrender1 libusb-1.0-0 chromium curl jq)
missing=()
for p in "${need_sys[@]}"; do
  dpkg-query -W -f='${Status}' "$p" 2>/dev/null | grep -q "install ok installed" || missing+=("$p")
done
if [ ${#missing[@]} -gt 0 ]; then
  if [ "$(id -u)" = 0 ] && command -v apt-get >/dev/null; then
    echo "bootstrap: installing system packages: ${missing[*]}" >&2
    (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq "${missing[@]}") >/dev/null
  else
    echo "bootstrap: please install these system packages: ${missing[*]}" >&2
  fi
fi

PY=${PYTHON:-}
if [ -z "$PY" ]; then
  for c in python3.11 python3.12 python3; do
    if command -v "$c" >/dev/null && "$c" -c 'import sys; sys.exit(sys.version_info < (3, 11))'; then PY=$c; break; fi
  done
fi
[ -n "$PY" ] || { echo "bootstrap: Python >= 3.11 is required" >&2; exit 1; }
[ -x .venv/bin/python ] || "$PY" -m venv .venv

stamp=.venv/.cadloc-installed
want=$(sha256sum pyproject.toml | cut -d' ' -f1)
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ] || ! .venv/bin/python -c 'import cadloc.cad' 2>/dev/null; then
  log=.venv/install.log
  echo "bootstrap: installing cadloc and its dependencies into .venv (log: $log)" >&2
  { .venv/bin/python -m pip install -q --upgrade pip && .venv/bin/python -m pip install -q -e ".[test]"; } \
    >"$log" 2>&1 || { tail -40 "$log" >&2; exit 1; }
  echo "$want" > "$stamp"
fi
