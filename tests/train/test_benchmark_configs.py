"""The named configs: ``benchmark=<Task>`` composes (hydra's compose API, as ``recipes/train.py`` does) and
parse_config reads the declared values; the YAML groups restate no dataclass default."""
from __future__ import annotations

import json
import sys
from dataclasses import asdict
from pathlib import Path

import pytest
import yaml
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf

from bbhgg.train.config import ExperimentConfig, LearnerConfig, MethodConfig, TaskConfig, parse_config, register_configs

CONF = Path(__file__).resolve().parents[2] / "recipes" / "conf"

BBOX = {"method.name": "bbox_hgg", "method.hgg": True, "method.boxes": "encoder", "method.state_extension": True,
        "method.distance": "graph", "method.graph_obstacles": "regions", "method.eta_warmup_cycles": 30,
        "method.eta_after_hgg_stop": 0, "method.eta_ramp_cycles": 20, "q_min": -50.0, "threads": 1,
        "eval_every": 2, "eval_async": True}
EXPECTED = {
    "FetchMovingObstacle": {**BBOX, "method.eta": -5.0, "method.eta_final": None, "max_cycles": 152},
    "FetchMovingCom": {**BBOX, "method.eta": -2.0, "method.eta_final": None, "max_cycles": 150},
    "FetchDoubleObstacle": {**BBOX, "method.eta": -2.0, "method.eta_final": -5.0, "method.eta_final_after": 45,
                            "method.max_obstacle_distance": 1.0, "max_cycles": 150},
    "FetchSlideObstacle": {**BBOX, "method.eta": -2.0, "method.eta_final": None, "max_cycles": 300},
    "FetchPush": {"method.name": "her", "method.hgg": False, "method.eta": -1.0, "task.epochs": 4, "max_cycles": 80,
                  "eval_every": 1, "eval_async": False, "cycles": 20, "episodes": 50, "threads": 2, "q_min": None},
}


def _compose(*overrides):
    register_configs()
    with initialize_config_dir(config_dir=str(CONF), version_base="1.3"):
        return compose(config_name="train", overrides=list(overrides))


@pytest.mark.parametrize("task", sorted(EXPECTED))
def test_benchmark_composes_and_parses_to_the_declared_values(task):
    cfg = parse_config(_compose(f"benchmark={task}", "seed=3"))
    assert cfg.task.name == task and cfg.seed == 3
    assert cfg.run_dir == f"runs/benchmark/{task}/{cfg.method.name}/seed3"
    assert cfg.learner == LearnerConfig()                      # ddpg, the paper's, at its defaults
    for key, value in EXPECTED[task].items():
        obj = cfg
        for part in key.split("."):
            obj = getattr(obj, part)
        assert obj == value, (task, key, obj, value)


def test_the_defaults_are_the_dataclasses():
    """Without overrides the composed config is the dataclasses' defaults but for the groups' named changes."""
    cfg = parse_config(_compose())
    ref = ExperimentConfig(task=TaskConfig(epochs=4), run_dir="runs/FetchPush/her/seed0")
    assert cfg == ref
    assert parse_config(_compose("learner=td3")).learner.name == "td3"


@pytest.mark.parametrize("path", sorted(p for g in ("method", "task", "learner") for p in (CONF / g).glob("*.yaml")))
def test_a_group_yaml_restates_no_default(path):
    defaults = asdict({"method": MethodConfig(), "task": TaskConfig(), "learner": LearnerConfig()}[path.parent.name])
    values = yaml.safe_load(path.read_text()) or {}
    same = {k: v for k, v in values.items() if k != "name" and defaults.get(k, object()) == v}
    assert not same, f"{path.name} restates defaults {same}"


def test_train_yaml_restates_no_default():
    values = yaml.safe_load((CONF / "train.yaml").read_text())
    defaults = asdict(ExperimentConfig())
    assert not {k: v for k, v in values.items() if defaults.get(k, object()) == v}
    assert OmegaConf.is_config(_compose())


def test_a_baseline_at_the_benchmark_budget_gets_its_own_run_dir():
    cfg = parse_config(_compose("benchmark=FetchMovingObstacle", "method=hgg", "seed=1"))
    main = parse_config(_compose("benchmark=FetchMovingObstacle", "seed=1"))
    assert cfg.method.name == "hgg" and cfg.max_cycles == main.max_cycles
    assert cfg.run_dir == "runs/benchmark/FetchMovingObstacle/hgg/seed1" != main.run_dir


@pytest.mark.parametrize("task", ["FetchMovingCom", "FetchDoubleObstacle", "FetchSlideObstacle"])
@pytest.mark.parametrize("method", ["hgg", "ghgg", "her"])
def test_a_baseline_on_a_benchmark_keeps_its_own_penalty(task, method):
    """Bbox-HGG's per-task penalty (method_task/bbox_hgg_<Task>.yaml) does not leak into a baseline at the
    benchmark's budget; the benchmark's execution and budget values still apply."""
    cfg = parse_config(_compose(f"benchmark={task}", f"method={method}"))
    assert cfg.method.name == method and cfg.method.eta == MethodConfig().eta == -1.0
    assert cfg.method.eta_final is None and cfg.method.max_obstacle_distance == MethodConfig().max_obstacle_distance
    assert cfg.max_cycles == EXPECTED[task]["max_cycles"] and cfg.q_min == -50.0


def test_the_per_task_values_follow_the_method_not_the_benchmark():
    """task=<Task> method=bbox_hgg gets the same per-task values as benchmark=<Task>; a command-line value wins."""
    cfg = parse_config(_compose("task=FetchDoubleObstacle", "method=bbox_hgg"))
    assert (cfg.method.eta, cfg.method.eta_final, cfg.method.eta_final_after) == (-2.0, -5.0, 45)
    cfg = parse_config(_compose("benchmark=FetchDoubleObstacle", "method.eta=-1", "method.eta_final=null"))
    assert (cfg.method.eta, cfg.method.eta_final) == (-1.0, None)
    assert parse_config(_compose("task=FetchDoubleObstacle", "method=real")).method.eta == -5.0   # real: its own


@pytest.mark.parametrize("path", sorted((CONF / "method_task").glob("*.yaml")))
def test_a_method_task_file_names_a_method_and_a_task_and_restates_no_default(path):
    method, task = path.stem.split("_Fetch")
    assert (CONF / "method" / f"{method}.yaml").is_file() and (CONF / "task" / f"Fetch{task}.yaml").is_file()
    values = yaml.safe_load(path.read_text()) or {}
    method_yaml = yaml.safe_load((CONF / "method" / f"{method}.yaml").read_text())
    defaults = {**asdict(MethodConfig()), **method_yaml}
    assert values and not {k: v for k, v in values.items() if defaults.get(k, object()) == v}


@pytest.mark.parametrize("path", sorted(p for p in CONF.glob("*.yaml") if "run_dir" in (yaml.safe_load(p.read_text()) or {})))
def test_a_recipe_that_reads_a_run_folder_writes_nothing_of_hydras_into_it(path):
    """Run folders are written only under their lock (bbhgg.train.run_folder): hydra's run dir is never inside one,
    and its job log goes to stdout."""
    values = yaml.safe_load(path.read_text())
    assert "${run_dir}" not in str(values.get("hydra", {}).get("run", {}).get("dir", ""))
    assert {"override hydra/job_logging": "stdout"} in values.get("defaults", []), path.name


@pytest.mark.parametrize("path", sorted(p for g in ("replay", "average") for p in (CONF / g).glob("*.yaml")))
def test_a_global_option_yaml_sets_top_level_fields_and_restates_no_default(path):
    """replay/ and average/ options (``@package _global_``): fields of ExperimentConfig, none at its default."""
    defaults = asdict(ExperimentConfig())
    values = yaml.safe_load(path.read_text())
    assert values and set(values) <= set(defaults) and not {k: v for k, v in values.items() if defaults[k] == v}


def test_the_replay_option_sets_the_energy_share_and_its_rules_hold():
    cfg = parse_config(_compose("benchmark=FetchMovingObstacle", "replay=starved_uniform"))
    assert (cfg.energy, cfg.energy_uniform, cfg.energy_uniform_below) == (True, 0.2, 0.25)
    assert parse_config(_compose("benchmark=FetchMovingObstacle")).energy_uniform == 0.0      # the paper's EBP
    with pytest.raises(ValueError, match="energy_uniform_below needs energy_uniform > 0"):
        parse_config(_compose("energy_uniform_below=0.25"))
    with pytest.raises(ValueError, match="it needs energy=true"):
        parse_config(_compose("energy=false", "energy_uniform=0.2"))
    with pytest.raises(ValueError, match="energy_uniform"):
        parse_config(_compose("energy_uniform=1.5"))


def test_the_average_option_keeps_an_average_of_the_actor():
    cfg = parse_config(_compose("benchmark=FetchMovingObstacle", "average=five_cycles"))
    assert cfg.average_cycles == 5.0 and parse_config(_compose("benchmark=FetchMovingObstacle")).average_cycles == 0.0
    assert cfg.fingerprint() != parse_config(_compose("benchmark=FetchMovingObstacle")).fingerprint()
    with pytest.raises(ValueError, match="average_cycles"):
        parse_config(_compose("average_cycles=-1"))


def _sweep_queue(script: Path) -> list[list[str]]:
    """The queue a sweep script builds (its ``QUEUE=()`` ... block, run by bash): one override list per run."""
    import subprocess

    text = script.read_text()
    block = text[text.index("QUEUE=()"):text.index("\njob() {")]
    out = subprocess.run(["bash", "-c", block + '\nprintf "%s\\n" "${QUEUE[@]}"'], capture_output=True, text=True,
                         check=True).stdout
    return [line.split() for line in out.splitlines() if line.strip()]


def test_every_run_of_the_protocol_sweep_composes_and_parses():
    """recipes/sweeps/protocol.sh: each queued run's overrides compose and parse (a refused config would only show
    once its turn came, hours into the sweep), into the run folder the queue names, with no seed used twice."""
    queue = _sweep_queue(CONF.parent / "sweeps" / "protocol.sh")
    assert len(queue) == 50 and len({q[0] for q in queue}) == 50
    for folder, *overrides in queue:
        cfg = parse_config(_compose(*overrides, "learner=td3", "replay=starved_uniform", "average=five_cycles",
                                    "learner.precision=auto", f"run_dir=runs/benchmark/{folder}"))
        task, method, seed = folder.split("/")
        assert cfg.task.name == task and seed == f"seed{cfg.seed}" and cfg.seed >= 201
        assert cfg.method.name == method.split("_no_state")[0].split("_eta")[0]
        if method == "bbox_hgg_eta-1":
            assert cfg.method.eta == -1.0 and cfg.method.eta_final is None
        if method == "bbox_hgg_no_state":
            assert not cfg.method.state_extension and cfg.method.eta_final == -5.0


def test_every_run_of_the_bf16_learning_check_composes_and_parses():
    """recipes/sweeps/precision_check.sh: the benchmark config with the bf16 learner, seeds 141-143, never used."""
    queue = _sweep_queue(CONF.parent / "sweeps" / "precision_check.sh")
    assert [q[0] for q in queue] == [f"FetchMovingObstacle/ddpg_bf16/seed{s}" for s in (141, 142, 143)]
    for folder, *overrides in queue:
        cfg = parse_config(_compose(*overrides, f"run_dir=runs/precision/{folder}"))
        assert cfg.learner.precision == "bfloat16" and cfg.learner.name == "ddpg"
        assert cfg.total_cycles == 152 and folder.endswith(f"seed{cfg.seed}")


_MISSED = {"arm": "ddpg", "met_targets": False}


@pytest.mark.parametrize("decision, expected", [
    ({"first": {"arm": "td3", "met_targets": True}, "second": None, "arm": "td3", "overrides": ["learner=td3"],
      "tested": "live"},
     ["td3 met", "td3", "learner=td3", "met", "live", "learner=td3"]),
    ({"first": _MISSED, "second": {"arm": "ddpg_starved_uniform", "met_targets": True}, "arm": "ddpg_starved_uniform",
      "overrides": ["learner=ddpg", "replay=starved_uniform"], "tested": "live"},
     ["ddpg missed", "ddpg_starved_uniform", "learner=ddpg replay=starved_uniform", "met", "live",
      "learner=ddpg replay=starved_uniform"]),
    ({"first": _MISSED, "second": _MISSED, "arm": "ddpg", "overrides": ["learner=ddpg"], "tested": None},
     ["ddpg missed", "ddpg", "learner=ddpg", "missed", "-", "-"]),
    ({"first": _MISSED, "second": _MISSED, "arm": "ddpg", "overrides": ["learner=ddpg", "average=five_cycles"],
      "tested": "average"},
     ["ddpg missed", "ddpg", "learner=ddpg average=five_cycles", "missed", "average",
      "learner=ddpg average=five_cycles"]),
    ({"first": _MISSED, "second": None, "arm": None, "overrides": None, "tested": None},
     ["ddpg missed", "-", "-", "-", "-", "-"]),
])
def test_the_sweeps_read_the_ab_choice(tmp_path, decision, expected):
    """_lib.sh's chosen: what `benchmark.py choice` decided, as the sweeps use it (`-`: it refuses, no choice yet);
    `first` asks without the second A/B's folder (ab2_FetchMovingObstacle.sh resumes while that A/B runs), `arm`,
    `overrides` and `targets` without the third's (ab3_FetchMovingObstacle.sh resumes while it runs), `tested` and
    `final` with it (the protocol needs them)."""
    import os
    import stat
    import subprocess

    fake = tmp_path / "bin" / "python"
    fake.parent.mkdir()
    (tmp_path / "decision.json").write_text(json.dumps(decision))
    fake.write_text(f"""#!/usr/bin/env bash
case "$1" in
  recipes/benchmark.py) echo "$*" >> {tmp_path}/calls; echo table; cat {tmp_path}/decision.json ;;
  *) exec {sys.executable} "$@" ;;
esac
""")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    lib = CONF.parent / "sweeps" / "_lib.sh"
    script = f"""set -u; cd {tmp_path}; source {lib}
for f in {" ".join(FIELDS)}; do v=$(chosen $f) || v=-; echo "$f=$v"; done"""
    p = subprocess.run(["bash", "-c", script], capture_output=True, text=True,
                       env={**os.environ, "PATH": f"{fake.parent}:{os.environ['PATH']}"}, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines() == [f"{f}={v}" for f, v in zip(FIELDS, expected)]
    calls = (tmp_path / "calls").read_text().splitlines()
    ab = "recipes/benchmark.py choice results/ab/FetchMovingObstacle"
    assert calls == [ab] + [f"{ab} results/ab2/FetchMovingObstacle"] * 3 + [
        f"{ab} results/ab2/FetchMovingObstacle results/ab3/FetchMovingObstacle"] * 2
    if expected[1] == "-":
        assert "no choice yet" in p.stderr
    elif expected[4] == "-":
        assert "no actor chosen yet" in p.stderr


FIELDS = ("first", "arm", "overrides", "targets", "tested", "final")


@pytest.mark.parametrize("passed, expected", [(True, "learner.precision=auto"), (False, ""), (None, "-")])
def test_the_protocol_reads_the_bf16_learning_check(tmp_path, passed, expected):
    """_lib.sh's precision_overrides: learner.precision=auto once the check passed, nothing once it failed, and a
    refusal (the protocol waits) while it has not finished."""
    import os
    import stat
    import subprocess

    fake = tmp_path / "bin" / "python"
    fake.parent.mkdir()
    (tmp_path / "check.json").write_text(json.dumps({"passed": passed, "reason": "1 of the 3 after seeds"}))
    fake.write_text(f"""#!/usr/bin/env bash
case "$1" in
  recipes/benchmark.py) echo "$*" >> {tmp_path}/calls; echo table; cat {tmp_path}/check.json ;;
  *) exec {sys.executable} "$@" ;;
esac
""")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    script = f"""set -u; cd {tmp_path}; source {CONF.parent / "sweeps" / "_lib.sh"}
v=$(precision_overrides) || v=-; echo "[$v]" """
    p = subprocess.run(["bash", "-c", script], capture_output=True, text=True,
                       env={**os.environ, "PATH": f"{fake.parent}:{os.environ['PATH']}"}, timeout=60)
    assert p.returncode == 0, p.stderr
    assert p.stdout.splitlines() == [f"[{expected}]"]
    assert (tmp_path / "calls").read_text().split() == [
        "recipes/benchmark.py", "same_learning", "--before", "results/ab/FetchMovingObstacle/ddpg",
        "--before", "results/ab2/FetchMovingObstacle/ddpg", "--before", "results/ab3/FetchMovingObstacle/ddpg",
        "--after", "results/precision/FetchMovingObstacle/ddpg_bf16", "--seeds", "3"]
    if passed is None:
        assert "has not finished" in p.stderr


def test_the_sweeps_shared_steps_resume_a_run_to_its_end_and_evaluate_once(tmp_path):
    """recipes/sweeps/_lib.sh with a stand-in ``python`` (first train call fails, second finishes): train_to_end
    resumes the run, a finished run is not trained again, evaluate_once evaluates once; chosen refuses A/Bs that
    are not complete."""
    import os
    import stat
    import subprocess

    fake = tmp_path / "bin" / "python"
    fake.parent.mkdir()
    fake.write_text(f"""#!/usr/bin/env bash
echo "$*" >> {tmp_path}/calls
case "$1" in
  recipes/train.py) d=${{@: -1}}; d=${{d#run_dir=}}; mkdir -p "$d"
     if [ -f "$d/started" ]; then touch "$d/result.json"; else touch "$d/started"; exit 3; fi ;;
  recipes/evaluate.py) for a in "$@"; do case "$a" in run_dir=*) d=${{a#run_dir=}};; tag=*) t=${{a#tag=}};;
       actor=*) c=${{a#actor=}};; esac; done
     if [ "$c" = tested ]; then touch "$d/eval-$t.json"; else touch "$d/eval-$t-$c.json"; fi ;;
  recipes/benchmark.py) exit 1 ;;
esac
""")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    lib = CONF.parent / "sweeps" / "_lib.sh"
    script = f"""set -u; cd {tmp_path}; sleep() {{ :; }}; source {lib}
train_to_end runs/x benchmark=FetchPush seed=1 && train_to_end runs/x benchmark=FetchPush seed=1
evaluate_once runs/x best 7 300; evaluate_once runs/x best 7 300
evaluate_once runs/x latest 7 300 average; evaluate_once runs/x latest 7 300 average; ls runs/x | grep eval- | tr '\n' ' '
chosen overrides && echo chose || echo refused
(exit 0) & a=$!; (exit 4) & b=$!; finish_lanes runs/x $a $b && echo lanes-ok || echo lanes-failed
(exit 0) & a=$!; finish_lanes runs/x $a && echo lanes-ok || echo lanes-failed"""
    p = subprocess.run(["bash", "-c", script], capture_output=True, text=True,
                       env={**os.environ, "PATH": f"{fake.parent}:{os.environ['PATH']}"}, timeout=60)
    assert p.returncode == 0, p.stderr
    calls = (tmp_path / "calls").read_text().splitlines()
    assert [c.split()[0] for c in calls] == ["recipes/train.py", "recipes/train.py", "recipes/evaluate.py",
                                            "recipes/evaluate.py", "recipes/benchmark.py", "recipes/archive_runs.py",
                                            "recipes/archive_runs.py"]
    assert calls[0].endswith("run_dir=runs/x") and "seed=7" in calls[2] and "episodes=300" in calls[2]
    assert calls[2].endswith("actor=tested") and "tag=latest" in calls[3] and calls[3].endswith("actor=average")
    assert "eval-best.json eval-latest-average.json" in p.stdout
    assert "resuming (attempt 1)" in p.stdout and p.stdout.split()[-3:] == ["refused", "lanes-failed", "lanes-ok"]


def test_the_live_diagnosis_reads_a_hard_linked_snapshot_and_records_the_runs_path(tmp_path):
    """recipes/sweeps/diagnose_live.sh (ONCE=1) with a stand-in ``python``: diagnose.py reads a snapshot of the
    run's latest two checkpoints (hard links, so a checkpoint the trainer rotates away meanwhile stays readable),
    the record names the run, the snapshot is removed, a finished run and a sample already taken are skipped."""
    import json
    import os
    import shutil
    import stat
    import subprocess
    import sys

    (tmp_path / "recipes" / "sweeps").mkdir(parents=True)
    shutil.copy(CONF.parent / "sweeps" / "diagnose_live.sh", tmp_path / "recipes" / "sweeps")
    real = sys.executable
    fake = tmp_path / "bin" / "python"
    fake.parent.mkdir()
    fake.write_text(f"""#!/usr/bin/env bash
[ "$1" = "-c" ] && exec {real} "$@"
d=${{2#run_dir=}}
echo "$d $3 links=$(stat -c %h "$d/latest-000002/state.json") $(ls "$d" | tr '\\n' ' ')" >> {tmp_path}/calls
echo '{{"run": "'"$d"'", "checkpoints": {{}}}}'
""")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    run = tmp_path / "runs" / "ab" / "T" / "arm" / "seed1"
    for c in ("latest-000001", "latest-000002"):
        (run / c).mkdir(parents=True)
        (run / c / "state.json").write_text("{}")
    (run / "latest").write_text("latest-000002")
    (run / "config.json").write_text("{}")
    (run / "log").mkdir()
    done = tmp_path / "runs" / "ab" / "T" / "arm" / "seed2"
    shutil.copytree(run, done)
    (done / "result.json").write_text("{}")
    env = {**os.environ, "PATH": f"{fake.parent}:{os.environ['PATH']}", "ONCE": "1"}
    for _ in range(2):                          # the second round finds the sample taken
        p = subprocess.run(["bash", str(tmp_path / "recipes" / "sweeps" / "diagnose_live.sh")], capture_output=True,
                           text=True, env=env, timeout=60)
        assert p.returncode == 0, p.stderr
    calls = (tmp_path / "calls").read_text().splitlines()
    assert len(calls) == 1
    snap, tags, links, *listing = calls[0].split()
    assert snap == "runs/.diagnose/ab_T_arm_seed1" and tags == "tags=[latest-000001,latest-000002]"
    assert links == "links=2" and sorted(listing) == ["config.json", "latest-000001", "latest-000002", "log"]
    record = json.loads((tmp_path / "results" / "ab" / "T" / "arm" / "seed1" / "diagnosis" / "cycle000002.json")
                        .read_text())
    assert record["run"] == "runs/ab/T/arm/seed1"
    assert not (tmp_path / "runs" / ".diagnose" / "ab_T_arm_seed1").exists()
    assert not (tmp_path / "results" / "ab" / "T" / "arm" / "seed2").exists()


def test_the_live_diagnosis_logs_why_a_sample_failed_and_runs_this_checkouts_bbhgg(tmp_path):
    """A diagnose.py that fails leaves its last error lines in the sweep's log (not only "failed"), and no sample;
    diagnose.py runs with the checkout first on PYTHONPATH, so an editable install of another tree is not used."""
    import os
    import shutil
    import stat
    import subprocess
    import sys

    (tmp_path / "recipes" / "sweeps").mkdir(parents=True)
    shutil.copy(CONF.parent / "sweeps" / "diagnose_live.sh", tmp_path / "recipes" / "sweeps")
    fake = tmp_path / "bin" / "python"
    fake.parent.mkdir()
    fake.write_text(f"""#!/usr/bin/env bash
[ "$1" = "-c" ] && exec {sys.executable} "$@"
echo "PYTHONPATH=$PYTHONPATH" >> {tmp_path}/calls
echo "Traceback (most recent call last):" >&2
echo "ModuleNotFoundError: No module named 'bbhgg'" >&2
exit 1
""")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    run = tmp_path / "runs" / "ab" / "T" / "arm" / "seed1"
    (run / "latest-000003").mkdir(parents=True)
    (run / "latest").write_text("latest-000003")
    (run / "config.json").write_text("{}")
    (run / "log").mkdir()
    env = {**os.environ, "PATH": f"{fake.parent}:{os.environ['PATH']}", "ONCE": "1", "PYTHONPATH": "/elsewhere"}
    p = subprocess.run(["bash", str(tmp_path / "recipes" / "sweeps" / "diagnose_live.sh")], capture_output=True,
                       text=True, env=env, timeout=60)
    assert p.returncode == 0, p.stderr
    assert "seed1: diagnose.py failed at latest-000003 (3 snapshots)" in p.stderr
    assert "    ModuleNotFoundError: No module named 'bbhgg'" in p.stderr
    calls = (tmp_path / "calls").read_text().splitlines()
    assert len(calls) == 3 and set(calls) == {f"PYTHONPATH={tmp_path}:/elsewhere"}
    assert not (tmp_path / "results").exists()
    assert not list((tmp_path / "runs" / ".diagnose").iterdir())


def test_a_sweep_skips_a_run_done_in_the_archive_and_sets_a_lost_attempt_aside(tmp_path):
    """recipes/sweeps/_lib.sh when run folders went with their machine (only results/ survives): a run whose
    archive holds its evaluation is skipped; one archived unfinished moves to <arm>/lost/seed<k>.<n> (counted, not
    overwritten by the new attempt) and starts again; a run whose folder is there is resumed, its archive left."""
    import os
    import stat
    import subprocess

    fake = tmp_path / "bin" / "python"
    fake.parent.mkdir()
    fake.write_text(f"""#!/usr/bin/env bash
echo "$*" >> {tmp_path}/calls
case "$1" in
  recipes/train.py) d=${{@: -1}}; d=${{d#run_dir=}}; mkdir -p "$d"; touch "$d/config.json" "$d/result.json" ;;
esac
""")
    fake.chmod(fake.stat().st_mode | stat.S_IEXEC)
    arm = tmp_path / "results" / "ab" / "T" / "a"
    for seed, files in ((1, ["config.json", "eval-best.json"]), (2, ["config.json"]), (3, ["config.json"])):
        (arm / f"seed{seed}" / "log" / "scalars" / "train").mkdir(parents=True)
        (arm / f"seed{seed}" / "log" / "scalars" / "train" / "success.csv").write_text("0,0.0\n1,0.5\n")
        for f in files:
            (arm / f"seed{seed}" / f).write_text("{}")
    (arm / "lost" / "seed2.1").mkdir(parents=True)              # an earlier lost attempt of seed 2
    (tmp_path / "runs" / "ab" / "T" / "a" / "seed3").mkdir(parents=True)
    (tmp_path / "runs" / "ab" / "T" / "a" / "seed3" / "config.json").write_text("{}")   # still here: resumed
    lib = CONF.parent / "sweeps" / "_lib.sh"
    script = f"""set -u; cd {tmp_path}; source {lib}
for s in 1 2 3; do d=runs/ab/T/a/seed$s; archived_done $d best && echo "skip $s" && continue; train_to_end $d seed=$s; done
archived_done runs/ab/T/a/seed2 best && echo wrong || echo "seed2 not done" """
    p = subprocess.run(["bash", "-c", script], capture_output=True, text=True,
                       env={**os.environ, "PATH": f"{fake.parent}:{os.environ['PATH']}"}, timeout=60)
    assert p.returncode == 0, p.stderr
    calls = (tmp_path / "calls").read_text().splitlines()
    assert [c.split()[-1] for c in calls] == ["run_dir=runs/ab/T/a/seed2", "run_dir=runs/ab/T/a/seed3"]
    assert "skip 1" in p.stdout and "seed2 not done" in p.stdout
    assert "archived at cycle 1 is now results/ab/T/a/lost/seed2.2" in p.stdout
    assert sorted(x.name for x in (arm / "lost").iterdir()) == ["seed2.1", "seed2.2"]
    assert not (arm / "seed2").exists() and (arm / "seed3" / "config.json").exists() and (arm / "seed1").exists()
    assert (arm / "lost" / "seed2.2" / "log" / "scalars" / "train" / "success.csv").read_text() == "0,0.0\n1,0.5\n"


def test_a_sweep_lane_starts_at_most_new_runs_fresh_runs_and_resumes_started_ones(tmp_path):
    """recipes/sweeps/_lib.sh's NEW_RUNS: a lane resumes every started run, starts at most NEW_RUNS new ones (each
    lane, a background subshell, counting its own), and NEW_RUNS=0 starts none."""
    import os
    import subprocess

    (tmp_path / "runs" / "b").mkdir(parents=True)
    (tmp_path / "runs" / "b" / "config.json").write_text("{}")          # b was started: always resumed
    lib = CONF.parent / "sweeps" / "_lib.sh"
    lane = "lane() { for r in a b c d; do may_start runs/$r && echo \"$1 go $r\" || echo \"$1 no $r\"; done; }"
    script = f"""set -u; cd {tmp_path}; source {lib}; {lane}
NEW_RUNS=1; lane x > x.out & a=$!; lane y > y.out & b=$!; wait $a $b; cat x.out y.out
NEW_RUNS=0; lane z; NEW_RUNS=; lane w"""
    p = subprocess.run(["bash", "-c", script], capture_output=True, text=True, env=dict(os.environ), timeout=60)
    assert p.returncode == 0, p.stderr
    said = [line for line in p.stdout.splitlines() if line[:2] in ("x ", "y ", "z ", "w ")]
    assert said == ["x go a", "x go b", "x no c", "x no d", "y go a", "y go b", "y no c", "y no d",
                    "z no a", "z go b", "z no c", "z no d", "w go a", "w go b", "w go c", "w go d"]
    assert "runs/c: not started (NEW_RUNS=1)" in p.stdout


def test_a_sweep_queue_runs_every_item_once_across_lanes_and_hands_back_what_a_lane_may_not_start(tmp_path):
    """recipes/sweeps/_lib.sh's run_queue: each item of QUEUE goes to one lane with its overrides; an item whose job
    returns 3 (not started under NEW_RUNS) is released for another lane; a failing job's item is not retried in
    the call; the archive runs once at the end."""
    import os
    import subprocess

    lib = CONF.parent / "sweeps" / "_lib.sh"
    script = f"""set -u; cd {tmp_path}; source {lib}; archive() {{ echo archived "$1" >> {tmp_path}/log; }}
QUEUE=("a x=1" "b x=2 y=3" "c x=4" "d x=5")
job() {{ echo "$BASHPID $1 $*" >> {tmp_path}/jobs; case $1 in runs/q/b) [ -e {tmp_path}/b_once ] && return 0;
  touch {tmp_path}/b_once; return 3 ;; runs/q/c) return 1 ;; esac; sleep 0.2; }}
ARCHIVE_EVERY=3600 run_queue runs/q 2 job"""
    p = subprocess.run(["bash", "-c", script], capture_output=True, text=True, env=dict(os.environ), timeout=60)
    assert p.returncode == 1, p.stderr                   # a lane whose job failed (c) makes the call fail
    jobs = [line.split(" ", 1)[1] for line in (tmp_path / "jobs").read_text().splitlines()]
    assert sorted(jobs) == ["runs/q/a runs/q/a x=1", "runs/q/b runs/q/b x=2 y=3", "runs/q/b runs/q/b x=2 y=3",
                            "runs/q/c runs/q/c x=4", "runs/q/d runs/q/d x=5"]   # b handed back once, then run
    assert (tmp_path / "log").read_text() == "archived runs/q\n"
    assert sorted(f.name for f in (tmp_path / "runs" / "q").iterdir()) == ["lane1.log", "lane2.log"]


def test_the_sweeps_archiver_leaves_no_sleep_behind(tmp_path):
    """recipes/sweeps/_lib.sh's archive_every: when the sweep exits, the archiver goes and so does its sleep (a
    sleep left in the sweep's folder made recipes/sweeps/pinned.sh refuse the next call for 30 minutes)."""
    import os
    import subprocess
    import time

    lib = CONF.parent / "sweeps" / "_lib.sh"
    marker = 4000 + os.getpid() % 1000          # a sleep length no other process uses
    script = f"""set -u; cd {tmp_path}; ARCHIVE_EVERY={marker}; source {lib}; archive() {{ :; }}
(archive_every runs/x; sleep 0.5)"""
    p = subprocess.run(["bash", "-c", script], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    time.sleep(0.5)
    left = subprocess.run(["pgrep", "-f", f"^sleep {marker}$"], capture_output=True, text=True).stdout.split()
    for pid in left:
        os.kill(int(pid), 9)
    assert not left


def test_every_folder_a_sweep_archives_is_linked_by_pinned_sh():
    """A sweep archives runs/<d> into $RESULTS/<d>; under recipes/sweeps/pinned.sh $RESULTS is a folder in runs/
    whose <d> links to this checkout's results/<d> only for the names pinned.sh lists: any other <d> would be archived
    inside runs/, out of git (the second A/B's archives were, until ab2 was listed)."""
    import re

    sweeps = CONF.parent / "sweeps"
    linked = re.search(r'^ARCHIVED="([^"]*)"', (sweeps / "pinned.sh").read_text(), re.M).group(1).split()
    archived = {m.group(1) for f in sweeps.glob("*.sh")
                for m in re.finditer(r"^\s*(?:archive|archive_every|finish_lanes|run_queue) runs/(\w+)", f.read_text(), re.M)}
    assert archived == {"ab", "ab2", "ab3", "benchmark", "precision"}
    assert archived <= set(linked)
    import importlib.util                  # and recipes/archive_runs.py keeps their paths (else: explorations/)
    spec = importlib.util.spec_from_file_location("archive_runs", CONF.parent / "archive_runs.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    assert all(re.fullmatch(module.DECLARED, d) for d in archived)


def test_a_pinned_sweep_runs_this_checkouts_script_on_the_pinned_commits_code(tmp_path):
    """recipes/sweeps/pinned.sh: the sweep script is this checkout's (a driver fixed after the commit), what it runs
    is a worktree of the commit (its working directory and first on PYTHONPATH), runs/ and results/ are this
    checkout's; a script that does not source _lib.sh is refused."""
    import os
    import shutil
    import subprocess
    import time

    repo = tmp_path / "repo"
    (repo / "recipes" / "sweeps").mkdir(parents=True)
    for name in ("pinned.sh", "_lib.sh"):
        shutil.copy(CONF.parent / "sweeps" / name, repo / "recipes" / "sweeps")
    (repo / "code.txt").write_text("pinned\n")
    (repo / ".gitignore").write_text("runs/\nresults/ab\nresults/benchmark\n")
    git = ["git", "-c", "user.email=t@t", "-c", "user.name=t"]
    subprocess.run([*git, "init", "-q"], cwd=repo, check=True)
    subprocess.run([*git, "add", "-A"], cwd=repo, check=True)
    subprocess.run([*git, "commit", "-qm", "pinned"], cwd=repo, check=True)
    commit = subprocess.run(["git", "rev-parse", "--short=7", "HEAD"], cwd=repo, capture_output=True, text=True,
                            check=True).stdout.strip()
    (repo / "code.txt").write_text("later\n")                     # this checkout moved on
    sweep = repo / "recipes" / "sweeps" / "s.sh"
    sweep.write_text('cd "$(dirname "$0")/../.."\nsource recipes/sweeps/_lib.sh\nmkdir -p runs\n'
                     '{ pwd -P; echo "$PYTHONPATH"; cat code.txt; echo "$RESULTS"; } > runs/out.txt\n')
    p = subprocess.run(["bash", "recipes/sweeps/pinned.sh", commit, "recipes/sweeps/s.sh"], cwd=repo,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    out = repo / "runs" / "out.txt"
    for _ in range(100):
        if out.exists() and len(out.read_text().splitlines()) == 4:
            break
        time.sleep(0.1)
    cwd, pythonpath, code, results = out.read_text().splitlines()
    worktree = (repo / "runs" / ".pinned" / commit).resolve()
    assert cwd == str(worktree) and pythonpath.split(":")[0] == str(worktree)
    assert code == "pinned" and Path(results) == (repo / "runs" / ".pinned" / f"{commit}.results").resolve()
    for d in ("ab", "ab2", "benchmark"):                                              # this checkout's archives,
        assert (Path(results) / d).resolve() == (repo / "results" / d).resolve()
    assert not (Path(results) / "explorations").exists()                               # and no INDEX.md to rewrite
    assert (worktree / "runs").resolve() == (repo / "runs").resolve()
    (Path(results) / "ab2").unlink()                                                   # a folder where a link
    (Path(results) / "ab2").mkdir()                                                    # belongs is refused
    p = subprocess.run(["bash", "recipes/sweeps/pinned.sh", commit, "recipes/sweeps/s.sh"], cwd=repo,
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2 and "not a link to results/ab2" in p.stderr
    (Path(results) / "ab2").rmdir()
    (repo / "recipes" / "sweeps" / "bare.sh").write_text("echo no lib\n")
    p = subprocess.run(["bash", "recipes/sweeps/pinned.sh", commit, "recipes/sweeps/bare.sh"], cwd=repo,
                       capture_output=True, text=True, timeout=60, env={**os.environ})
    assert p.returncode == 2 and "does not source _lib.sh" in p.stderr
