#!/usr/bin/env bash
# The Blender add-on's headless test (test_addon.py beside this file) on Debian's Blender and on
# the `bpy` wheels from PyPI, with the release binary. Installs what is missing: Blender with
# apt-get, each wheel into a venv under integrations/blender/.venv/ (git-ignored). Prints
# "skipped: ..." only where a package cannot be installed; a failing test fails the run.
#   BPY_VERSIONS   wheels to test (default: 4.2.0, the first with extensions, and 5.0.1, the newest)
#   UNBLOCK_BIN    the unblock binary (default: target/release/unblock)
set -euo pipefail
cd "$(dirname "$0")/../../.."
test_script=integrations/blender/tests/test_addon.py
export UNBLOCK_BIN="${UNBLOCK_BIN:-$PWD/target/release/unblock}"
[ -x "$UNBLOCK_BIN" ] || cargo build --release --bin unblock

if ! command -v blender >/dev/null 2>&1 && command -v apt-get >/dev/null 2>&1; then
  echo "installing Debian's blender"
  (apt-get update -qq && DEBIAN_FRONTEND=noninteractive apt-get install -y -qq blender) >/dev/null 2>&1 || true
fi
if command -v blender >/dev/null 2>&1; then
  echo "== $(blender --version 2>/dev/null | head -1)"
  blender -b --factory-startup --python-exit-code 1 --python "$test_script"
else
  echo "skipped: Debian's blender cannot be installed here (apt-get install -y blender failed)"
fi

python=$(command -v python3.11 || command -v python3 || true)
if [ -z "$python" ] || ! "$python" -c 'import sys; sys.exit(sys.version_info[:2] != (3, 11))'; then
  echo "skipped: the bpy wheels need Python 3.11 (found: ${python:-none})"
  exit 0
fi
for version in ${BPY_VERSIONS:-4.2.0 5.0.1}; do
  venv=integrations/blender/.venv/bpy-$version
  if [ ! -x "$venv/bin/python" ] || ! "$venv/bin/python" -c "import bpy" >/dev/null 2>&1; then
    echo "installing bpy==$version into $venv"
    if ! ("$python" -m venv "$venv" && "$venv/bin/pip" install -q "bpy==$version"); then
      echo "skipped: bpy $version cannot be installed (pip install bpy==$version failed)"
      continue
    fi
  fi
  echo "== bpy $version"
  "$venv/bin/python" "$test_script"
done
