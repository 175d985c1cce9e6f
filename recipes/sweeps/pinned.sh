#!/usr/bin/env bash
# Run a sweep with the code of one commit, whatever this checkout moves on to meanwhile (an A/B's arms and its
# later seeds must run the same code):
#
#   bash recipes/sweeps/pinned.sh 42a2f7e recipes/sweeps/ab_FetchMovingObstacle.sh     # start or resume it
#   NEW_RUNS=1 bash recipes/sweeps/pinned.sh ...     # each lane starts at most one run from cycle 0 (_lib.sh)
#
# It makes (once) a detached git worktree of <commit> in runs/.pinned/<commit> (git-ignored), whose runs/ is
# this checkout's runs/, and starts the sweep in the background, archiving into this checkout's results/ab, ab2, ab3,
# benchmark and precision (RESULTS). The sweep script (which runs, in what order, what is skipped as done) is this checkout's; what it
# runs (recipes/, bbhgg/, the configs) is the commit's: the sweep works in that worktree (CODE, see _lib.sh), with
# its bbhgg first on PYTHONPATH (each start's commit is in the run's starts.jsonl).
# Its output: runs/.pinned/<commit>.log.
set -euo pipefail
cd "$(dirname "$0")/../.."
commit=$(git rev-parse --verify "$1^{commit}")
short=$(git rev-parse --short=7 "$commit")
script=$2
w=runs/.pinned/$short
if [ ! -d "$w" ]; then
  mkdir -p runs/.pinned
  git worktree add --detach "$w" "$commit"
fi
[ -e "$w/runs" ] || ln -s ../.. "$w/runs"                        # runs/.pinned/<c>/runs -> runs
# The sweep's $RESULTS: links to this checkout's results/<d> for every runs/<d> a sweep archives (`archive runs/<d>`
# writes $RESULTS/<d>; a folder missing here would be archived inside runs/, out of git), and no explorations/ (the
# commit's archive_runs.py would rewrite its INDEX.md in the commit's format).
ARCHIVED="ab ab2 ab3 benchmark precision"
r=runs/.pinned/$short.results
mkdir -p "$r"
for d in $ARCHIVED; do
  mkdir -p "results/$d"
  if [ -e "$r/$d" ] && [ ! -L "$r/$d" ]; then   # archives already written there would stay out of git
    echo "$r/$d is a folder, not a link to results/$d: move its contents into results/$d and remove it" >&2; exit 2
  fi
  [ -L "$r/$d" ] || ln -s "../../../results/$d" "$r/$d"
done
export RESULTS="$(cd "$r" && pwd -P)"                           # the sweeps archive to $RESULTS when it is set
[ -f "$script" ] || { echo "$script: no such sweep" >&2; exit 2; }
grep -q "source recipes/sweeps/_lib.sh" "$script" || { echo "$script does not source _lib.sh: it would not run in $w" >&2; exit 2; }
script=$(cd "$(dirname "$script")" && pwd -P)/$(basename "$script")
here=$(cd "$w" && pwd -P)
for p in /proc/[0-9]*; do                                       # one sweep per worktree: a second one's runs
  if [ "$(readlink "$p/cwd" 2>/dev/null)" = "$here" ]; then     # would be refused by their locks
    echo "a process already runs in $w (pid ${p#/proc/}): that sweep is still going" >&2; exit 1
  fi
done
CODE=$here PYTHONPATH="$here${PYTHONPATH:+:$PYTHONPATH}" setsid nohup bash "$script" >> "runs/.pinned/$short.log" 2>&1 < /dev/null &
echo "started $script on the code of $short (pid $!): runs/.pinned/$short.log"
