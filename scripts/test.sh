#!/usr/bin/env bash
# Runs every check of the project: formatting and lints, the Rust tests, the Python tests.
# Assumes the environment is set up (see .ci/run, which sets it up and then calls this).
set -euo pipefail
cd "$(dirname "$0")/.."

step() { printf '\n==> %s\n' "$*"; }

step "cargo fmt --check"
cargo fmt --all -- --check

step "cargo clippy (workspace, all targets, -D warnings)"
cargo clippy --workspace --all-targets -- -D warnings
cargo clippy -p ikmo-kin --features python --lib -- -D warnings

step "ruff"
ruff check python tests benchmarks blender

step "stubtest (python/ikmo/_kin.pyi against the built extension)"
python -m mypy.stubtest ikmo._kin

step "cargo test --workspace"
cargo test --workspace

step "pytest"
# Exit code 5 means "no tests collected": for the main suite that is a failure (tests went
# missing), so it is passed through unchanged.
python -m pytest "$@"
