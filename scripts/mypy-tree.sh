#!/usr/bin/env bash
# mypy cannot follow setuptools' editable finder: lay the four folders out as the `cadloc` namespace they
# install into (symlinks under build/mypy), then check that tree with the settings in pyproject.toml.
set -euo pipefail
cd "$(dirname "$0")/.."
tree=build/mypy/cadloc
mkdir -p "$tree"
for pkg in cad alignment robot service; do
  [ -L "$tree/$pkg" ] || ln -sfn "../../../$pkg" "$tree/$pkg"
done
exec .venv/bin/mypy "$@"
