#!/bin/sh
# Create (idempotently) the Python venv for the fmpy/pytest validation at
# target/venv with the pinned requirements of tests/python/requirements.txt.
# Usage: tests/python/setup_venv.sh   (from anywhere; paths are repo-relative)
set -eu
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
venv="$root/target/venv"
req="$here/requirements.txt"
stamp="$venv/.requirements.sha256"
want=$(sha256sum "$req" | cut -d' ' -f1)
if [ -x "$venv/bin/python" ] && [ -f "$stamp" ] && [ "$(cat "$stamp")" = "$want" ]; then
    echo "setup_venv: $venv is up to date"
    exit 0
fi
if [ ! -x "$venv/bin/python" ]; then
    echo "setup_venv: creating $venv"
    mkdir -p "$root/target"
    python3 -m venv "$venv"
fi
echo "setup_venv: installing $(grep -cv '^\s*#' "$req") pinned packages from $req"
"$venv/bin/python" -m pip install --disable-pip-version-check -q -r "$req"
echo "$want" > "$stamp"
echo "setup_venv: done ($("$venv/bin/python" -c 'import fmpy, numpy, scipy, pytest; print("fmpy", fmpy.__version__, "numpy", numpy.__version__, "scipy", scipy.__version__, "pytest", pytest.__version__)'))"
