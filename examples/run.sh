#!/usr/bin/env bash
# The main job: build an FMU from the default scene (the spatial flexible
# two-link arm of slides 15–23, examples/arm3d/scene.toml) and run its closed
# loop with fmpy, once per plant fidelity with the same script, printing a
# short summary of each, and draw them in one picture
# (target/fmu/NAME_closed_loop.png: δe and tip deviation per fidelity).
# Usage: bash examples/run.sh [SCENE [ARGS...]]
#   SCENE's directory must hold closed_loop.py; ARGS go to it, e.g.
#   bash examples/run.sh examples/arm3d/stiff.toml --variant stiff
#   bash examples/run.sh examples/two_link_planar/scene.toml      (the planar arm)
set -euo pipefail
cd "$(dirname "$0")/.."
scene="${1:-examples/arm3d/scene.toml}"
shift || true
dir="$(dirname "$scene")"
name="$(basename "$dir")"
base="$(basename "$scene" .toml)"
if [ "$base" != "scene" ]; then name="${name}_$base"; fi
mkdir -p target/fmu
fmu="target/fmu/$name.fmu"

bash tests/python/setup_venv.sh >&2
echo "== fmu-build $scene -> $fmu (the first build compiles the crates: a few minutes)" >&2
cargo run --release -p fmu-build -- "$scene" -o "$fmu"
if grep -q -- "--fidelity" "$dir/closed_loop.py"; then
    runs=()
    for fidelity in nonlinear perturbation ami; do
        echo "== closed loop ($dir/closed_loop.py), fidelity $fidelity" >&2
        csv="target/fmu/${name}_closed_loop_$fidelity.csv"
        target/venv/bin/python "$dir/closed_loop.py" "$fmu" --fidelity "$fidelity" --csv "$csv" "$@"
        runs+=("$fidelity=$csv")
    done
    png="target/fmu/${name}_closed_loop.png"
    target/venv/bin/python examples/plot_closed_loop.py \
        --title "$name: closed loop (decoupled PID), every fidelity" --out "$png" "${runs[@]}"
    echo "== picture: $png (CSV per fidelity beside it)" >&2
else
    echo "== closed loop ($dir/closed_loop.py)" >&2
    target/venv/bin/python "$dir/closed_loop.py" "$fmu" "$@"
fi
