#!/usr/bin/env bash
# The generators' validation table of the README in one command: build (scripts/setup.sh), the
# synthetic prior (`hoi run jobs/generators.toml`: 520 episodes through the pipeline, cached
# after the first run), training of all four models (`hoi train jobs/train-generators.toml`;
# resumed, not redone, when gen-out/checkpoint is complete), then validation on the unseen test
# object, 24 conditions × 4 samples, printed as the table and written to gen-out/validation.json.
# About 9 + 14 + 3 minutes on 2 cores from nothing.
#
#   scripts/generators.sh [extra `hoi validate` options, e.g. --ddim-steps 10 or --json]
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
"$HOI" run jobs/generators.toml
"$HOI" train jobs/train-generators.toml
"$HOI" validate gen-out/checkpoint --data gen-out/prior --split test --max-conditions 24 --samples 4 \
  --out gen-out/validation.json "$@"
