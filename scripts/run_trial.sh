#!/usr/bin/env bash
# The main job: a whole trial with all nodes (player, plant, MPC, recorder as separate processes),
# recorded to a rosbag2-compatible MCAP bag, then the validation report of that bag.
# Creates and builds the environment first (idempotent). Output: runs/<UTC time>/.
# Extra arguments go to launch_trial (e.g. --mode lockstep --duration 10 --profile ap_0p3_2p0).
set -eo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# shellcheck disable=SC1091
source "$here/env.sh"
cd "$HEADNECK_ROOT"
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 100) + 1 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE="${ROS_AUTOMATIC_DISCOVERY_RANGE:-LOCALHOST}"
export HEADNECK_CACHE="${HEADNECK_CACHE:-$HEADNECK_ROOT/build/codegen-cache}"
run="runs/$(date -u +%Y%m%dT%H%M%SZ)"
mkdir -p "$run"
echo "[trial] output in $run"
ros2run() { "$HEADNECK_ROOT/install/$1/lib/$1/$2" "${@:3}"; }
ros2run headneck_lab launch_trial --stack "$(python -c 'from headneck_plant.resources import config_path; print(config_path("stack.yaml", "headneck_lab"))')" \
  --bag-dir "$run/bag" "$@"
ros2run headneck_lab report --bag "$run/bag" --out "$run/report"
echo "[trial] done: bag $run/bag, report $run/report/report.md"
