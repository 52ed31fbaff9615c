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
echo "==> cargo test"
cargo test --workspace
echo "==> pytest"
python -m pytest -q python/tests
