#!/usr/bin/env bash
# The main job: build an FMU from the default scene and run a closed loop on
# it with fmpy, printing a short summary. Usage: bash examples/run.sh [SCENE]
set -euo pipefail
cd "$(dirname "$0")/.."
scene="${1:-examples/ltv_oscillator/scene.toml}"
dir="$(dirname "$scene")"
name="$(basename "$dir")"
mkdir -p target/fmu
fmu="target/fmu/$name.fmu"

bash tests/python/setup_venv.sh >&2
echo "== fmu-build $scene -> $fmu" >&2
cargo run --release -q -p fmu-build -- "$scene" -o "$fmu"
echo "== closed loop ($dir/closed_loop.py)" >&2
target/venv/bin/python "$dir/closed_loop.py" "$fmu"
