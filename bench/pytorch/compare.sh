#!/usr/bin/env bash
# The paper's method in jointlab and in PyTorch, side by side, each pinned to the same core:
# examples/ci/paper-method.json (the paper's RKNN by cost (5), the controller by cost (7), one
# thread) and bench/pytorch/paper_pipeline.py (the same experiment written with torch). Prints
# each run's wall time by phase and its settled tracking, then the ratio of the medians.
#
#   bench/pytorch/compare.sh [--core N] [--runs N] [--torch-runs N] [--binary PATH]
#
# Needs Debian's python3-torch (scripts/setup.sh --with-pytorch installs it).
set -euo pipefail
here="$(cd "$(dirname "$0")" && pwd)"
root="$(cd "$here/../.." && pwd)"
core=0 runs=3 torch_runs=1 binary="$root/build/jointlab"
while [ $# -gt 0 ]; do
  case "$1" in
    --core) core="$2"; shift 2 ;;
    --runs) runs="$2"; shift 2 ;;
    --torch-runs) torch_runs="$2"; shift 2 ;;
    --binary) binary="$2"; shift 2 ;;
    *) echo "compare.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
py=/usr/bin/python3  # Debian's interpreter: python3-torch is installed for it
if ! "$py" -c 'import torch' 2>/dev/null; then
  echo "compare.sh: $py cannot import torch; install Debian's python3-torch" \
       "(scripts/setup.sh --with-pytorch)" >&2
  exit 2
fi
[ -x "$binary" ] || { echo "compare.sh: no jointlab binary at $binary (build it first)" >&2; exit 2; }
out="$(mktemp -d)"
trap 'rm -rf "$out"' EXIT
echo "# core $core; $(nproc) cores; $(grep -m1 'model name' /proc/cpuinfo | cut -d: -f2 | sed 's/^ //')"
for i in $(seq "$runs"); do
  taskset -c "$core" "$binary" run "$root/examples/ci/paper-method.json" --out "$out/j$i" >/dev/null
  "$py" - "$out/j$i/result.json" <<'PY'
import json, sys
d = json.load(open(sys.argv[1]))
t, m = d["timing"], d["metrics"]
# One thread: identify_s is the sum of the RKNN's fit and the fits beside it (the grey-box model
# at 2 and 4 substeps and the linear model, which the experiment compares); the PyTorch
# pipeline fits the RKNN alone.
rknn = t["identify_s"] - t.get("joint_s", 0.0) - t.get("linear_s", 0.0)
print(json.dumps({"who": "jointlab", "whole_s": t["total_s"], "identify_s": t["identify_s"],
                  "rknn_s": rknn, "beside_s": t["identify_s"] - rknn, "train_s": t["controller_s"],
                  "plant_s": t["plant_s"], "method_s": t["total_s"] - (t["identify_s"] - rknn),
                  "settled_max_error_deg": m["tracking_settled_max_error_deg"],
                  "settled_rmse_deg": m["tracking_settled_rmse_deg"]}))
PY
done | tee "$out/jointlab.jsonl"
for i in $(seq "$torch_runs"); do
  taskset -c "$core" "$py" "$here/paper_pipeline.py" --threads 1 --seed "$i" |
    "$py" -c 'import json,sys; d=json.load(sys.stdin); d["who"]="pytorch"; print(json.dumps(d))'
done | tee "$out/pytorch.jsonl"
"$py" - "$out/jointlab.jsonl" "$out/pytorch.jsonl" <<'PY'
import json, statistics, sys
j = [json.loads(l) for l in open(sys.argv[1])]
p = [json.loads(l) for l in open(sys.argv[2])]
mj = statistics.median(r["whole_s"] for r in j)
mp = statistics.median(r["whole_s"] for r in p)
print(f"# median whole experiment: jointlab {mj:.3f} s ({len(j)} runs), "
      f"PyTorch {mp:.1f} s ({len(p)} runs): {mp / mj:.0f} x")
mm = statistics.median(r["method_s"] for r in j)
print(f"# the same work alone (jointlab without the fits it compares beside the RKNN): "
      f"{mm:.3f} s: {mp / mm:.0f} x")
PY
