#!/usr/bin/env bash
# The training-seed spread of the README (stage `generators`): train the flow model and the
# DDPM baseline of jobs/train-generators.toml once per seed, each alone into its own
# checkpoint (training is deterministic per seed and model, so each is the model the full job
# trains with that seed), validate each on every test condition (4 samples each; the DDPM
# checkpoints also with 10 DDIM steps), and print one table with the means.
#
#   scripts/seed-study.sh OUT_DIR [SEED ...]        (default seeds: 0 1 2)
#
# Needs the prior of jobs/generators.toml (gen-out/prior) and `hoi` (HOI_BIN, else on PATH);
# set FLOW_OPTIONS to extra lines for [flow] (no '#'; \n between lines), e.g.
# 'time_sampling = "cosmap"\ninput_scaling = true'. About 7 min per
# flow seed and 9 min per DDPM seed on 2 cores. VALIDATE=0 trains only (a folder already
# trained is kept), for the sampling benchmark, which validates the checkpoints itself and
# times both samplers in the same run; the command it takes is printed at the end.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
out="${1:?usage: scripts/seed-study.sh OUT_DIR [SEED ...]}"
shift
seeds=("$@")
[ ${#seeds[@]} -gt 0 ] || seeds=(0 1 2)
hoi="${HOI_BIN:-hoi}"
prior="$root/gen-out/prior"
[ -f "$prior/manifest.jsonl" ] || { echo "$prior: no prior dataset (run: hoi run jobs/generators.toml)" >&2; exit 2; }
mkdir -p "$out"
out="$(cd "$out" && pwd)"
for seed in "${seeds[@]}"; do
  for model in flow ddpm; do
    name="$model-$seed"
    cfg="$out/$name.toml"
    # The job's config with this seed, this model alone, this folder and the absolute dataset.
    sed -e "s#^dataset = .*#dataset = \"$prior\"#" \
        -e "s#^models = .*#models = [\"$model\"]#" \
        -e "s#^out = .*#out = \"$out/$name\"#" \
        -e "s#^seed = .*#seed = $seed#" \
        -e "s#^\[flow\]#[flow]\n${FLOW_OPTIONS:-}#" \
        "$root/jobs/train-generators.toml" > "$cfg"
    if [ "${VALIDATE:-1}" = 0 ] && [ -f "$out/$name/checkpoint.json" ]; then
      echo "==> $name: trained already"
      continue
    fi
    echo "==> $name: train"
    "$hoi" train "$cfg" > "$out/$name.train.log" 2>&1
    [ "${VALIDATE:-1}" = 0 ] && continue
    extra=()
    [ "$model" = ddpm ] && extra=(--ddim-steps 10)
    echo "==> $name: validate (every test condition × 4)"
    "$hoi" validate "$out/$name" --data "$prior" --split test --max-conditions 0 --samples 4 \
      --model "$model" "${extra[@]}" --out "$out/$name.json" > /dev/null
  done
done
ckpts=()
for seed in "${seeds[@]}"; do ckpts+=("$out/flow-$seed" "$out/ddpm-$seed"); done
echo "the sampling benchmark over these checkpoints (every test condition):"
echo "  HOI_CONDITIONS=0 HOI_CHECKPOINTS=$(IFS=:; echo "${ckpts[*]}") cargo bench -p hoiprior-generators --bench sampling --profile dev"
[ "${VALIDATE:-1}" = 0 ] && exit 0
python3 - "$out" "${seeds[@]}" <<'EOF'
import json, sys
out, seeds = sys.argv[1], sys.argv[2:]
keys = ["penetration_depth_cm", "intersection_volume_cm3", "contact_ratio", "contact_rate", "sim_displacement_cm", "sim_success_rate", "strict_success_rate"]
rows = {}
for seed in seeds:
    for model, names in [("flow", ["flow"]), ("ddpm", ["ddpm", "ddim"])]:
        for m in json.load(open(f"{out}/{model}-{seed}.json"))["models"]:
            if m["model"] in names:
                rows.setdefault(m["model"], []).append((seed, [m[k] for k in keys]))
print(f"{'model':<6} {'seed':>5} {'pen cm':>8} {'vol cm3':>8} {'contact':>8} {'c.rate':>7} {'disp cm':>8} {'sim ok':>7} {'strict':>7}")
for name, rs in rows.items():
    for seed, v in rs + [("mean", [sum(r[1][i] for r in rs) / len(rs) for i in range(len(keys))])]:
        print(f"{name:<6} {seed:>5} {v[0]:8.3f} {v[1]:8.3f} {v[2]:8.4f} {v[3]:7.2f} {v[4]:8.2f} {v[5]:7.3f} {v[6]:7.3f}")
EOF
