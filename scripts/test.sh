#!/usr/bin/env bash
# Run the whole test suite: format, lints, generated-schema check, Rust tests, Python tests.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
echo "==> cargo fmt --check"
cargo fmt --all --check
echo "==> cargo clippy -D warnings"
cargo clippy --workspace --all-targets --quiet -- -D warnings
echo "==> generated schemas are current"
cargo run --quiet -p hoiprior-schemas --bin gen-schemas -- --check
echo "==> generated references (docs/reference: CLI, configuration) are current"
"$HOI" reference --check
echo "==> cargo test"
# Snapshots are found from this checkout, also when the shared target directory holds test
# binaries built from a clone at another path (insta would look under that clone).
export INSTA_WORKSPACE_ROOT="$PWD"
cargo test --workspace
echo "==> pytest"
python -m pytest -q python/tests
