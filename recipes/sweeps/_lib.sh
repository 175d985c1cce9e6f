# What the sweeps of recipes/sweeps/ share (sourced by them, from the repository root): the A/B's choice, a run
# trained to its end through resumes, an evaluation made once, the logs archived every 30 minutes.
# RESULTS: where archives go and A/B results are read (default results/; recipes/sweeps/pinned.sh sets it).
RESULTS=${RESULTS:-results}
export MUJOCO_GL=egl LP_NUM_THREADS=0 OMP_NUM_THREADS=1   # two runs share the cores: one learner thread each

# ab_choice <A/B results folder>: print the arm the A/B chose; fail unless each arm has 6 finished, evaluated seeds
ab_choice() {
  local out
  out=$(python recipes/benchmark.py ab "$1" --complete 6) || return 1      # its last line: the JSON of the arms
  python -c 'import json, sys; print(next(a for a, s in json.loads(sys.argv[1]).items() if s["chosen"]))' "${out##*$'\n'}"
}

# train_to_end <run_dir> <overrides...>: train, resuming a started run, until result.json (3 tries); a run that
# still stops is left for the next call to resume, never dropped
train_to_end() {
  local dir=$1 attempt; shift
  for attempt in 1 2 3; do
    [ -f "$dir/result.json" ] && return 0
    if ! python recipes/train.py "$@" run_dir="$dir"; then
      echo "$(date -u +%FT%TZ) $dir: train.py failed, resuming (attempt $attempt)"
      sleep 30
    fi
  done
  [ -f "$dir/result.json" ] || { echo "$dir did not finish; the next call resumes it"; return 1; }
}

# evaluate_once <run_dir> <tag> <eval seed> <episodes>: recipes/evaluate.py, unless eval-<tag>.json exists
evaluate_once() {
  [ -f "$1/eval-$2.json" ] || python recipes/evaluate.py run_dir="$1" tag="$2" seed="$3" episodes="$4"
}

# archive <runs subfolder>: its runs' logs and evaluations to $RESULTS (recipes/archive_runs.py)
archive() { python recipes/archive_runs.py "$1" --dst "$RESULTS" > /dev/null; }

# archive_every <runs subfolder>: archive it every 30 minutes in the background (pid in ARCHIVER) until the
# sweep exits
archive_every() {
  ( while sleep 1800; do archive "$1"; done ) &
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
