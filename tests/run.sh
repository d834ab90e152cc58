#!/usr/bin/env bash
# The project's test command: every Rust test (release mode: the physics
# tests integrate real trajectories) and the Python/fmpy tests against FMUs
# that fmu-build makes. Installs what it needs (crates via cargo, a venv with
# fmpy under target/venv). Usage: bash tests/run.sh
set -euo pipefail
cd "$(dirname "$0")/.."

echo "== cargo test --release --workspace --no-fail-fast"
cargo test --release --workspace --no-fail-fast

echo "== Python venv (target/venv) with fmpy"
bash tests/python/setup_venv.sh

echo "== pytest tests/python"
set +e
target/venv/bin/python -m pytest -q tests/python
status=$?
set -e
if [ "$status" -eq 5 ]; then
    echo "pytest collected no tests" >&2
    exit 1
fi
exit "$status"
