#!/usr/bin/env bash
# The main job: a whole trial with all nodes (player, plant, MPC, recorder as separate processes),
# recorded to a rosbag2-compatible MCAP bag, then the validation report of that bag.
# Creates and builds the environment first (idempotent). Output: runs/<UTC time>/.
# Default: the whole 0.3-4 Hz anterior-posterior multisine profile (84 s) in lockstep (deterministic, every
# tick answered). Extra arguments go to launch_trial, e.g. `--mode realtime` (wall clock; see
# the README on real-time margins on 2 cores), `--profile ap_0p3_2p0`, `--duration 20`.
set -eo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# shellcheck disable=SC1091
source "$here/env.sh"
set -eo pipefail   # env.sh leaves errexit off for interactive shells that source it
cd "$HEADNECK_ROOT"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 1 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export HEADNECK_CACHE="${HEADNECK_CACHE:-$HEADNECK_ROOT/build/codegen-cache}"
run="runs/$(date -u +%Y%m%dT%H%M%SZ)"
mkdir -p "$run"
echo "[trial] output in $run"
ros2run() { "$HEADNECK_ROOT/install/$1/lib/$1/$2" "${@:3}"; }
stack="$(python -c 'from headneck_plant.resources import config_path
print(config_path("stack.yaml", "headneck_lab"))')"
status=0
ros2run headneck_lab launch_trial --stack "$stack" --mode lockstep --profile ap_0p3_4p0 \
  --bag-dir "$run/bag" "$@" || status=$?
if [ -f "$run/bag/metadata.yaml" ]; then
  ros2run headneck_lab report --bag "$run/bag" --out "$run/report" || status=$(( status ? status : $? ))
  echo "[trial] bag $run/bag, report $run/report/report.md"
fi
echo "[trial] exit $status"
exit "$status"
