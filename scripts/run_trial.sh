#!/usr/bin/env bash
# The main job: a whole trial with all nodes (player, plant, MPC, recorder as separate processes),
# recorded to a rosbag2-compatible MCAP bag, then the validation report of that bag.
# Creates and builds the environment first (idempotent). Output: runs/<UTC time>/.
# Default: 60 s of the 0.3-4 Hz anterior-posterior multisine in real time (200 Hz wall clock; the
# acceptance trial of docs/real_time.md). Extra arguments go to launch_trial and override
# the defaults (the last occurrence wins), e.g. `--mode lockstep --duration 84` (the whole profile,
# deterministic, faster than real time), `--profile ap_0p3_2p0`, `--duration 20`.
set -eo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# shellcheck disable=SC1091
source "$here/env.sh"
set -eo pipefail   # env.sh leaves errexit off for interactive shells that source it
cd "$HEADNECK_ROOT"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 1 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
run="runs/$(date -u +%Y%m%dT%H%M%SZ)"
mkdir -p "$run"
echo "[trial] output in $run"
ros2run() { "$HEADNECK_ROOT/install/$1/lib/$1/$2" "${@:3}"; }
stack="$(python -c 'from headneck_common.resources import config_path
print(config_path("stack.yaml", "headneck_bringup"))')"
# the report's offline reference runs the trial's MPC settings (--mpc-config FILE, last wins)
report_mpc=()
args=("$@")
for i in "${!args[@]}"; do
  case "${args[$i]}" in
    --mpc-config) report_mpc=(--mpc-config "${args[$((i + 1))]:-}") ;;
    --mpc-config=*) report_mpc=(--mpc-config "${args[$i]#--mpc-config=}") ;;
  esac
done
status=0
ros2run headneck_bringup launch_trial --stack "$stack" --mode realtime --duration 60 \
  --profile ap_0p3_4p0 --bag-dir "$run/bag" "$@" || status=$?
if [ -f "$run/bag/metadata.yaml" ]; then
  ros2run headneck_analysis report --bag "$run/bag" --out "$run/report" "${report_mpc[@]}" \
    || status=$(( status ? status : $? ))
  echo "[trial] bag $run/bag, report $run/report/report.md"
fi
echo "[trial] exit $status"
exit "$status"
