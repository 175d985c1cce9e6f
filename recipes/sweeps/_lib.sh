# What the sweeps of recipes/sweeps/ share (sourced by them, from the repository root): the A/Bs' choice, a run
# trained to its end through resumes, an evaluation made once, the logs archived every 30 minutes.
# RESULTS: where archives go and A/B results are read (default results/; recipes/sweeps/pinned.sh sets it).
# CODE: the tree whose recipes/ and bbhgg/ the sweep runs (default: this checkout; recipes/sweeps/pinned.sh sets it
# to a worktree of the pinned commit, and the sweep, which is this checkout's, goes on there).
RESULTS=${RESULTS:-results}
export MUJOCO_GL=egl LP_NUM_THREADS=0 OMP_NUM_THREADS=1   # two runs share the cores: one learner thread each
if [ -n "${CODE:-}" ]; then cd "$CODE" || exit 2; fi

# chosen first|arm|overrides|targets|tested|final: the learner A/Bs' choice on FetchMovingObstacle (`recipes/benchmark.py
# choice`, docs/learner-ab.md). `first`: the first A/B's arm and whether it met its targets ("ddpg missed");
# `arm`: the chosen config's arm (the second A/B's where the first's arm missed a target); `overrides`: that
# config's overrides ("learner=ddpg replay=starved_uniform"); `targets`: whether that arm met its A/B's targets
# ("met" or "missed"); these four never read the third A/B. `tested`: the
# actor tested, checkpointed and shipped ("live", or "average" if the third A/B, needed where the second's arm missed
# a target, chose it); `final`: the overrides with the third A/B's average ("... average=five_cycles") if it chose
# it. Fails unless every A/B the field needs has 6 finished, evaluated seeds per arm.
chosen() {
  local out args=("$RESULTS/ab/FetchMovingObstacle")
  [ "$1" = first ] || args+=("$RESULTS/ab2/FetchMovingObstacle")
  case $1 in tested|final) args+=("$RESULTS/ab3/FetchMovingObstacle") ;; esac
  out=$(python recipes/benchmark.py choice "${args[@]}") || return 1
  python -c '
import json, sys
field, d = sys.argv[1], json.loads(sys.argv[2])
if field == "first":
    print(d["first"]["arm"], "met" if d["first"]["met_targets"] else "missed")
elif d["overrides"] is None:
    sys.exit("no choice yet: the first A/B missed a target, and the second (ab2_FetchMovingObstacle.sh) has not run")
elif field in ("tested", "final") and d["tested"] is None:
    sys.exit("no actor chosen yet: the second A/B missed a target, and the third (ab3_FetchMovingObstacle.sh) has not run")
elif field == "tested":
    print(d["tested"])
elif field == "targets":
    print("met" if (d["second"] or d["first"])["met_targets"] else "missed")
else:
    print(d["arm"] if field == "arm" else " ".join(d["overrides"]))' "$1" "${out##*$'\n'}"
}

# precision_overrides: the learner precision of the protocol's runs (docs/learner-ab.md, "Learning check: the learner
# in bfloat16"): "learner.precision=auto" if the check passed, nothing if it failed; fails while it has not finished
precision_overrides() {
  local out
  out=$(python recipes/benchmark.py same_learning --before "$RESULTS/ab/FetchMovingObstacle/ddpg" \
        --before "$RESULTS/ab2/FetchMovingObstacle/ddpg" --before "$RESULTS/ab3/FetchMovingObstacle/ddpg" \
        --after "$RESULTS/precision/FetchMovingObstacle/ddpg_bf16" --seeds 3) || return 1
  python -c '
import json, sys
d = json.loads(sys.argv[1])
if d["passed"] is None:
    sys.exit("the bf16 learning check has not finished (recipes/sweeps/precision_check.sh): " + d["reason"])
print("learner.precision=auto" if d["passed"] else "")' "${out##*$'\n'}"
}

# NEW_RUNS: how many runs each lane may start from cycle 0 in this call (default: no limit); runs already started
# are resumed whatever it says. Run folders, checkpoints included, live on the machine: one that will be taken back
# before a run can finish should start none, and NEW_RUNS=0 finishes only what was started.
NEW_RUNS=${NEW_RUNS:-}
_NEW_STARTED=0

# may_start <run_dir>: true for a started run (its folder holds config.json), and for a new one while this lane (a
# background subshell: the count is its own) has started fewer than NEW_RUNS
may_start() {
  if [ -e "$1/config.json" ] || [ -z "$NEW_RUNS" ]; then return 0; fi
  [ "$_NEW_STARTED" -lt "$NEW_RUNS" ] || { echo "$(date -u +%FT%TZ) $1: not started (NEW_RUNS=$NEW_RUNS)"; return 1; }
  _NEW_STARTED=$((_NEW_STARTED + 1))
}

# archived <run_dir>: where recipes/archive_runs.py keeps the run runs/<ab|benchmark>/... ($RESULTS/<same path>)
archived() { echo "$RESULTS/${1#runs/}"; }

# archived_done <run_dir> <eval tag>...: true when the run folder is gone but its archive holds these evaluations
# (a finished run whose folder went with its machine: nothing is left to train or evaluate)
archived_done() {
  local dir=$1 tag; shift
  [ ! -e "$dir/config.json" ] || return 1
  for tag in "$@"; do [ -f "$(archived "$dir")/eval-$tag.json" ] || return 1; done
}

# set_lost_aside <run_dir>: a run whose archive holds logs but whose folder is gone (lost with its machine, its
# checkpoints with it) starts again at cycle 0; the archived attempt moves to <arm>/lost/seed<k>.<n> beside the
# seeds, where `recipes/benchmark.py ab` counts it, so the new attempt's archive does not overwrite it
set_lost_aside() {
  local dir=$1 a n=1
  a=$(archived "$dir")
  [ ! -e "$dir/config.json" ] && [ -f "$a/config.json" ] || return 0
  while [ -e "$(dirname "$a")/lost/$(basename "$a").$n" ]; do n=$((n + 1)); done
  mkdir -p "$(dirname "$a")/lost" && mv "$a" "$(dirname "$a")/lost/$(basename "$a").$n" || return 1
  local to; to=$(dirname "$a")/lost/$(basename "$a").$n
  echo "$(date -u +%FT%TZ) $dir: its folder is gone and its archive is not evaluated: the attempt archived at" \
       "cycle $(tail -1 "$to/log/scalars/train/success.csv" 2>/dev/null | cut -d, -f1) is now $to; the run starts" \
       "again at cycle 0"
}

# train_to_end <run_dir> <overrides...>: train, resuming a started run, until result.json (3 tries); a run that
# still stops is left for the next call to resume, never dropped; a run lost with its folder is set aside first
train_to_end() {
  local dir=$1 attempt; shift
  set_lost_aside "$dir" || return 1
  for attempt in 1 2 3; do
    [ -f "$dir/result.json" ] && return 0
    if ! python recipes/train.py "$@" run_dir="$dir"; then
      echo "$(date -u +%FT%TZ) $dir: train.py failed, resuming (attempt $attempt)"
      sleep 30
    fi
  done
  [ -f "$dir/result.json" ] || { echo "$dir did not finish; the next call resumes it"; return 1; }
}

# evaluate_once <run_dir> <tag> <eval seed> <episodes> [actor]: recipes/evaluate.py, unless its file exists
# (eval-<tag>.json, or with an actor other than the one the checkpoint tested eval-<tag>-<actor>.json)
evaluate_once() {
  local actor=${5:-tested} file=$1/eval-$2.json
  [ "$actor" = tested ] || file=$1/eval-$2-$actor.json
  [ -f "$file" ] || python recipes/evaluate.py run_dir="$1" tag="$2" seed="$3" episodes="$4" actor="$actor"
}

# archive <runs subfolder>: its runs' logs and evaluations to $RESULTS (recipes/archive_runs.py)
archive() { python recipes/archive_runs.py "$1" --dst "$RESULTS" > /dev/null; }

# archive_every <runs subfolder>: archive it every 30 minutes in the background (pid in ARCHIVER) until the
# sweep exits; its sleep goes with it (a sleep left behind in the sweep's folder would make pinned.sh refuse the
# next call for up to 30 minutes: "a process already runs")
archive_every() {
  ( trap 'kill $s 2>/dev/null; exit 0' TERM; while true; do sleep "${ARCHIVE_EVERY:-1800}" & s=$!; wait $s; archive "$1"; done ) &
  ARCHIVER=$!
  trap 'kill $ARCHIVER 2>/dev/null' EXIT
}

# finish_lanes <runs subfolder> <pid>...: wait for every lane, archive the subfolder once more; non-zero if a lane
# failed (the sweeps' last step)
finish_lanes() {
  local folder=$1 rc=0 p; shift
  for p in "$@"; do wait "$p" || rc=1; done
  archive "$folder"
  return $rc
}

# run_queue <runs subfolder> <lanes> <job>: run the items of the array QUEUE ("<run folder below the subfolder>
# <overrides...>" each), <lanes> side by side, each lane taking the next item that no lane holds; <job> <run_dir>
# <overrides...> trains, evaluates and archives one item: 0 done, 3 not started here (NEW_RUNS; another lane may
# take it), anything else failed (left for the next call, which resumes it; the call then exits non-zero).
# Lane output: <subfolder>/lane<k>.log. Archives every 30 minutes meanwhile, and once more at the end.
run_queue() {
  local folder=$1 lanes=$2 job=$3 k
  _QUEUE_CLAIMS=$(mktemp -d)                               # one folder per item a lane holds
  _lane() {
    local i item rc=0
    for i in "${!QUEUE[@]}"; do
      mkdir "$_QUEUE_CLAIMS/$i" 2>/dev/null || continue    # another lane holds it
      set -- ${QUEUE[$i]}
      item=$1; shift
      "$job" "$folder/$item" "$@"
      case $? in
        0) ;;
        3) rmdir "$_QUEUE_CLAIMS/$i" ;;                   # not started here: another lane may take it
        *) rc=1 ;;                                        # left for the next call (it resumes the run)
      esac
    done
    return $rc
  }
  mkdir -p "$folder"
  archive_every "$folder"
  trap 'kill $ARCHIVER 2>/dev/null; rm -rf "$_QUEUE_CLAIMS"' EXIT
  local pids=()
  for k in $(seq 1 "$lanes"); do _lane >> "$folder/lane$k.log" 2>&1 & pids+=($!); done
  finish_lanes "$folder" "${pids[@]}"
}
