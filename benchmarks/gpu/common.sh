# The preamble every campaign script of benchmarks/gpu shares; source it first:
#   . "$(dirname "$0")/common.sh"          # $REPO, $M, job; the environment the runs need
#   R=${R:-/tmp/xx}; LOCAL=${LOCAL:-...}   # the script's own defaults
#   campaign_dir LOCAL                     # $R made, $R and the named directories absolute, cd /tmp
# Expects the wheels and the project installed in /tmp/site (../shared/device/README.md).
# shellcheck shell=bash
REPO=$(cd "$(dirname "${BASH_SOURCE[0]}")/../.." && pwd)
export PYTHONPATH=/tmp/site PYTHONUNBUFFERED=1 MODSNAKE_QUIET=1 OMP_NUM_THREADS=1
M="python3 -m modsnake_warp.cli"

campaign_dir() {  # campaign_dir [VAR...]: mkdir $R; $R and each named directory absolute; $R/status emptied; cd /tmp
  mkdir -p "$R"
  R=$(cd "$R" && pwd)
  local var
  for var in "$@"; do  # absolute: the runs start from /tmp; a directory not there is left as given
    [ -d "${!var}" ] && printf -v "$var" '%s' "$(cd "${!var}" && pwd)"
  done
  # KEEP_STATUS=1: a second call of one campaign (scaling.sh's LOCAL=DIR) appends to the first one's status
  [ "${KEEP_STATUS:-0}" = 1 ] || : > "$R/status"
  cd /tmp || exit 1  # not the checkout: python -m would import its unmapped modsnake_warp/ before /tmp/site
}

job() {  # job NAME [LIMIT] CMD...: CMD's log in $R/NAME.log, its start and exit code in $R/status; LIMIT [s]
  local name=$1 limit=; shift
  if [[ $1 =~ ^[0-9]+$ ]]; then limit=$1; shift; fi
  echo "== $name start $(date +%T)" >> "$R/status"
  if [ -n "$limit" ]; then timeout "$limit" "$@" > "$R/$name.log" 2>&1; else "$@" > "$R/$name.log" 2>&1; fi
  echo "== $name rc=$? end $(date +%T)" >> "$R/status"
}

all_done() {  # the campaign's last status line
  echo "== all done $(date +%T)" >> "$R/status"
}
