#!/usr/bin/env bash
# Runs the paper experiment on the README's other joints and other sine references and prints
# each run's settled cut (`improvement`, %) and settled max (deg), one line per joint or sine:
# the figures of the README's "How firm these figures are".
#   scripts/generalisation.sh [--controller 'JSON fields'] [--rknn 'JSON fields'] [--seeds "1 2 3 4"]
#                             [joints|sines|untuned|all]
# --controller adds fields to the spec's controller section (e.g. '"distill_starts": 1'), --rknn
# to its rknn section (e.g. '"joint_lost_motion": "off"').
# Needs a built ./build/jointlab (or JOINTLAB=path) and python3.
set -euo pipefail
jl="${JOINTLAB:-./build/jointlab}"
ctl=""
rk=""
seeds="1 2 3 4"
what="all"
while [ $# -gt 0 ]; do
  case "$1" in
    --controller) ctl="$2"; shift 2 ;;
    --rknn) rk="$2"; shift 2 ;;
    --seeds) seeds="$2"; shift 2 ;;
    joints|sines|untuned|all) what="$1"; shift ;;
    *) echo "generalisation: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
[ -x "$jl" ] || { echo "generalisation: $jl not found (build first, or set JOINTLAB)" >&2; exit 2; }

joints=(
  'paper joint|'
  'twice the friction|"plant":{"tau_C0":1000,"R_G":1528}'
  'c_LM x2|"plant":{"c_LM":2.88e6,"phi_B":0.075e-3,"tau_E0":200.8}'
  'Coulomb 0.5|"plant":{"tau_C0":250,"tau_E0":100}'
  'printed, 0.6 Hz|"plant":{"stiffness":"printed","phi_LM":0.45e-3},"reference":{"kind":"sine","frequency_hz":0.6}'
  'soft gear|"plant":{"phi_B":0.30e-3,"phi_LM":0.44e-3,"tau_C0":750,"c_G":4.47e6}'
)
# Joints no default was tuned on (the README's second table).
untuned=(
  'phi_B 0.05e-3|"plant":{"phi_B":0.05e-3}'
  'phi_B .25 phi_LM .35|"plant":{"phi_B":0.25e-3,"phi_LM":0.35e-3}'
  'phi_B .05 phi_LM .2|"plant":{"phi_B":0.05e-3,"phi_LM":0.2e-3,"tau_E0":216}'
  'tau_E0 300|"plant":{"tau_E0":300}'
  'c_G 6e6|"plant":{"c_G":6e6}'
  'stiff gear|"plant":{"c_G":12e6,"c_LM":2e6}'
  'tau_C0 700 R_G 500|"plant":{"tau_C0":700,"R_G":500}'
  'printed, 1 Hz|"plant":{"stiffness":"printed"}'
  'J_A 1500|"plant":{"J_A":1500}'
  'J_A 800|"plant":{"J_A":800}'
  'friction x2, 0.7/1.5|"plant":{"tau_C0":1000,"R_G":1528},"reference":{"kind":"sine","amplitude_deg":0.7,"frequency_hz":1.5}'
  'phi_LM .5, continuous|"plant":{"phi_LM":0.5e-3,"tau_E0":504}'
  'phi_LM .6, continuous|"plant":{"phi_LM":0.6e-3,"tau_E0":648}'
  'phi_LM .6 alone|"plant":{"phi_LM":0.6e-3}'
)
sines=()
for a_f in 0.3:0.5 0.3:1.0 0.3:2.0 0.5:0.5 0.5:2.0 0.7:0.8 0.7:1.5 1.0:0.5 1.0:1.0 1.0:2.0; do
  a="${a_f%%:*}"; f="${a_f##*:}"
  sines+=("sine $a deg $f Hz|\"reference\":{\"kind\":\"sine\",\"amplitude_deg\":$a,\"frequency_hz\":$f}")
done
cases=()
case "$what" in
  joints) cases=("${joints[@]}") ;;
  sines) cases=("${sines[@]}") ;;
  untuned) cases=("${untuned[@]}") ;;
  all) cases=("${joints[@]}" "${sines[@]}") ;;
esac

for c in "${cases[@]}"; do
  label="${c%%|*}"; fields="${c#*|}"
  line=$(printf '%-24s' "$label")
  for s in $seeds; do
    spec="{\"type\":\"experiment\",\"plots\":false${fields:+,}$fields,\"rknn\":{\"seed\":$s${rk:+,}$rk},\"controller\":{\"seed\":$s${ctl:+,}$ctl}}"
    fig=$(echo "$spec" | "$jl" run --json - 2>/dev/null | python3 -c '
import json, sys
m = json.load(sys.stdin)["metrics"]
print("%5.1f %% %.4f" % (100 * m["improvement"], m["tracking_settled_max_error_deg"]))' 2>/dev/null || echo "failed")
    line="$line  $fig"
  done
  echo "$line"
done
