#!/usr/bin/env bash
# Build everything and run the main job on the embedded demo data: `hoi run jobs/demo.toml`
# (synthetic episodes -> every stage -> the prior dataset in demo-out/job/prior; run it again and
# nothing is redone), then `hoi demo`, the tour of every source and stage (EgoDex- and
# GRAB-layout episodes, the HOT3D sample clips, lift, align) under demo-out/.
set -euo pipefail
source "$(dirname "${BASH_SOURCE[0]}")/setup.sh"
"$HOI" run jobs/demo.toml
"$HOI" run jobs/demo.toml
"$HOI" demo --out demo-out
"$HOI" inspect demo-out/mcap/egodex-0.mcap
