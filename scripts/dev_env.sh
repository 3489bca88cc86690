# Source me (bash) for a development shell WITHOUT rebuilding: the venv, the ROS wheels' ament
# index, the package sources on PYTHONPATH and the top-level config/ as config directory.
# Run `source scripts/env.sh` once first so that the venv exists.
_hn_root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
# shellcheck disable=SC1091
source "$_hn_root/.venv/bin/activate"
# shellcheck disable=SC1091
source "$_hn_root/.venv/local_setup.sh"
for _p in headneck_common headneck_plant headneck_mpc perturbation_player headneck_analysis headneck_bag headneck_monitor headneck_vehicle headneck_bringup; do
  PYTHONPATH="$_hn_root/src/$_p${PYTHONPATH:+:$PYTHONPATH}"
done
export PYTHONPATH
export HEADNECK_CONFIG_DIR="$_hn_root/config"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
unset _hn_root _p
