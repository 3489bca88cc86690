#!/usr/bin/env bash
# Run the whole test suite (pure, in-process node and multi-process tests) in the project's own
# environment, which it creates and builds first (idempotent). Extra arguments go to pytest.
#   ./scripts/run_tests.sh            everything (what CI runs): the quick tiers on every core,
#                                     then the process and real-time tiers in one process
#   ./scripts/run_tests.sh ARGS...    one pytest run with ARGS (e.g. -m unit, -k plant -x)
#   ./scripts/run_tests.sh --quick    the unit and node tiers only: no child processes, no
#                                     wall-clock timing, one pytest-xdist worker per core, each
#                                     on a DDS domain of its own (the development loop)
set -eo pipefail
here="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
# shellcheck disable=SC1091
source "$here/env.sh"
cd "$HEADNECK_ROOT"
# Every run gets its own DDS domain, kept on this machine (tests isolate further per process,
# headneck_common.testing). ROS 2's safe range on Linux is 0..101; 0 is left to other software.
export ROS_DOMAIN_ID="${ROS_DOMAIN_ID:-$(( (RANDOM % 101) + 1 ))}"
export ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST
quick=(-m 'not process and not realtime' -n auto --dist loadfile)
if [ "${1:-}" = "--quick" ]; then
  shift
  exec python -m pytest -p no:cacheprovider "${quick[@]}" "$@"
fi
if [ "$#" -gt 0 ]; then     # a selection of one's own: one pytest run, in one process
  exec python -m pytest -p no:cacheprovider "$@"
fi
# Everything: the unit and node tiers on every core first, then the process and real-time
# tiers in one process (they start nodes and measure timing: no second worker beside them).
status=0
python -m pytest -p no:cacheprovider "${quick[@]}" || status=$?
python -m pytest -p no:cacheprovider -m 'process or realtime' || status=$(( status ? status : $? ))
exit "$status"
