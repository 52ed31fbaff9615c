#!/usr/bin/env bash
# Fingerprints of the outputs a refactor must leave bit-identical, written into OUT:
#   - the demo job's prior (SHA-256 of every file, h5dump of every episode) and manifest;
#   - the synthetic eval sets (SHA-256) and `hoi eval align` on seeds 3, 4 (50 episodes) and
#     5, 6 (100), `hoi eval propagate` on seed 3 (20 episodes), as JSON;
#   - a short generator run: a 40-episode prior, 200 training steps per model, the checkpoint's
#     SHA-256 and `hoi validate` on 4 test conditions.
# Compare two runs (before and after) with `scripts/fingerprint.sh --compare A B` (timings aside).
# usage: scripts/fingerprint.sh HOI OUT | scripts/fingerprint.sh --compare A B
set -euo pipefail
ROOT="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
if [ "${1:-}" = "--compare" ]; then
    exec python3 - "$2" "$3" <<'PY'
import json, pathlib, sys
a, b = map(pathlib.Path, sys.argv[1:3])
def strip(x):
    if isinstance(x, dict):
        return {k: strip(v) for k, v in x.items() if not any(t in k for t in ("ms_per", "s_per", "seconds", "_ms", "timing", "param_ids"))}
    return [strip(v) for v in x] if isinstance(x, list) else x
bad = 0
for f in sorted(p.name for p in a.iterdir()):
    if f.endswith(".txt"):
        continue
    x, y = a / f, b / f
    if not y.exists():
        print(f"MISSING {f}"); bad += 1; continue
    same = strip(json.loads(x.read_text())) == strip(json.loads(y.read_text())) if f.endswith(".json") else x.read_bytes() == y.read_bytes()
    print(("same     " if same else "DIFFERENT") + f" {f}")
    bad += not same
sys.exit(1 if bad else 0)
PY
fi
HOI=$(realpath "$1"); OUT=$(realpath -m "$2")
rm -rf "$OUT"; mkdir -p "$OUT"; T=$(mktemp -d); trap 'rm -rf "$T"' EXIT
export HOI_PYTHON="${HOI_PYTHON:-$ROOT/.venv/bin/python}"
cp -r "$ROOT/jobs" "$T/jobs"
(cd "$T" && "$HOI" run jobs/demo.toml > "$OUT/demo-run.txt" 2>&1)
for f in "$T"/demo-out/job/prior/*/*.hdf5; do (cd "$(dirname "$f")" && h5dump "$(basename "$f")") > "$OUT/$(basename "$f").dump"; done
(cd "$T/demo-out/job/prior" && find . -type f | sort | xargs sha256sum) > "$OUT/demo-prior.sha"
for s in 3 4 5 6; do
    n=$([ "$s" -le 4 ] && echo 50 || echo 100)
    "$HOI" synth --out "$T/align-$s" --episodes "$n" --seed "$s" --no-render --jitter-mm 3 > /dev/null
    (cd "$T/align-$s" && find . -type f | sort | xargs sha256sum) > "$OUT/set-$s.sha"
    "$HOI" eval align "$T/align-$s" --json > "$OUT/eval-align-$s.json"
done
"$HOI" synth --out "$T/prop-3" --episodes 20 --seed 3 --no-render > /dev/null
"$HOI" eval propagate "$T/prop-3" --json > "$OUT/eval-propagate-3.json"
sed -e 's/episodes = 520/episodes = 40/' -e "s#\.\./gen-out#$T/gen#g" "$ROOT/jobs/generators.toml" > "$T/gen-prior.toml"
sed -e "s#\.\./gen-out#$T/gen#g" -e 's/^steps = [0-9]*/steps = 200/' -e 's/recognizer_steps = [0-9]*/recognizer_steps = 60/' \
    -e 's/checkpoint_every = [0-9]*/checkpoint_every = 100/' "$ROOT/jobs/train-generators.toml" > "$T/gen-train.toml"
"$HOI" run "$T/gen-prior.toml" > "$OUT/gen-run.txt" 2>&1
(cd "$T/gen/prior" && find . -type f -name '*.hdf5' | sort | xargs sha256sum) > "$OUT/gen-prior.sha"
"$HOI" train "$T/gen-train.toml" > "$OUT/train.txt" 2>&1
# The weights by tensor name (burn writes the tensors of a file in no fixed order, and random
# parameter ids into the optimizer state), and the checkpoint record.
python3 - "$T/gen/checkpoint" "$OUT/checkpoint-tensors.json" <<'PY'
import hashlib, json, pathlib, struct, sys
out = {}
for f in sorted(pathlib.Path(sys.argv[1]).glob("*.safetensors")):
    b = f.read_bytes(); n = struct.unpack("<Q", b[:8])[0]; h = json.loads(b[8 : 8 + n]); h.pop("__metadata__", None)
    for k in sorted(h):
        lo, hi = h[k]["data_offsets"]
        out[f"{f.stem}/{k}"] = [h[k]["dtype"], h[k]["shape"], hashlib.sha256(b[8 + n + lo : 8 + n + hi]).hexdigest()]
pathlib.Path(sys.argv[2]).write_text(json.dumps(out, indent=1))
PY
cp "$T/gen/checkpoint/checkpoint.json" "$OUT/checkpoint.json"
"$HOI" validate "$T/gen/checkpoint" --data "$T/gen/prior" --split test --max-conditions 4 --samples 2 --json > "$OUT/validate.json"
echo "fingerprints in $OUT"
