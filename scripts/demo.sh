#!/usr/bin/env bash
# Build everything and run the main job on the embedded demo data.
# Until the bulk job runner lands, the main job is `hoi demo`: generated EgoDex and GRAB episodes
# plus the shared HOT3D sample clips, converted to MCAP and inspected, then transitions, lift, align,
# and the prior dataset (propagate, export) of the synthetic episodes.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
"$HOI" demo --out demo-out
"$HOI" inspect demo-out/mcap/egodex-0.mcap
