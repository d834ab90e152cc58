#!/usr/bin/env bash
# The main job: build an FMU from the default scene (the flexible two-link arm,
# examples/two_link_planar) and run its closed loop with fmpy, once per plant
# fidelity with the same script, printing a short summary of each.
# Usage: bash examples/run.sh [SCENE]   (SCENE's directory must hold closed_loop.py)
set -euo pipefail
cd "$(dirname "$0")/.."
scene="${1:-examples/two_link_planar/scene.toml}"
dir="$(dirname "$scene")"
name="$(basename "$dir")"
mkdir -p target/fmu
fmu="target/fmu/$name.fmu"

bash tests/python/setup_venv.sh >&2
echo "== fmu-build $scene -> $fmu" >&2
cargo run --release -q -p fmu-build -- "$scene" -o "$fmu"
if grep -q -- "--fidelity" "$dir/closed_loop.py"; then
    for fidelity in nonlinear perturbation ami; do
        echo "== closed loop ($dir/closed_loop.py), fidelity $fidelity" >&2
        target/venv/bin/python "$dir/closed_loop.py" "$fmu" --fidelity "$fidelity"
    done
else
    echo "== closed loop ($dir/closed_loop.py)" >&2
    target/venv/bin/python "$dir/closed_loop.py" "$fmu"
fi
