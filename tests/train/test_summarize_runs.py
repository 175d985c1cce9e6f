"""recipes/summarize_runs.py: the results tables' figures read back from a run folder's logs and evaluation."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]


def _write(run: Path, name: str, rows: dict) -> None:
    path = run / "log" / "scalars" / f"{name}.csv"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text("".join(f"{k},{v}\n" for k, v in rows.items()))


@pytest.mark.slow
def test_summary_of_a_run(tmp_path, recipe):
    run = tmp_path / "runs" / "FetchMovingCom" / "bbox_hgg" / "seed1"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"task": {"name": "FetchMovingCom"}, "seed": 1, "episodes": 50,
                                                 "method": {"name": "bbox_hgg", "eta": -2.0, "hgg": True}}))
    _write(run, "counters/env_steps", {c: 5000 * c for c in range(1, 7)})
    _write(run, "train/hgg_active", {1: 1.0, 2: 1.0, 3: 0.0, 4: 0.0, 5: 0.0, 6: 0.0})
    _write(run, "train/eta", {1: -1.0, 2: -1.0, 3: -1.0, 4: -1.5, 5: -2.0, 6: -2.0})
    _write(run, "test/success", {2: 0.1, 4: 0.5, 6: 0.5})          # two equal bests: the first is the checkpoint
    _write(run, "test/success_N0", {2: 0.0, 4: 0.2, 6: 0.4})
    _write(run, "test/success_N2", {2: 0.05, 4: 0.8, 6: 0.8})
    _write(run, "test/success_N4", {2: 0.1, 4: 0.8, 6: 0.85})      # the paper's ~0.40 / ~0.80 / ~0.80: met at 6
    _write(run, "time/cpu", {c: 60.0 * c for c in range(1, 7)})
    _write(run, "time/wall_clock", {c: 120.0 * c for c in range(1, 7)})
    _write(run, "time/collect", {c: 10.0 + c for c in range(1, 7)})      # mean 13.5
    _write(run, "time/test_wall", {2: 20.0, 4: 30.0})
    (run / "eval-best.json").write_text(json.dumps({"cycle": 4, "success": 0.48, "success_N0": 0.3, "success_N2": 0.4,
                                                    "success_N4": 0.45, "contact_steps": 1.25, "collision_steps": 2.5,
                                                    "outcomes": {"clean": 0.3, "touched": 0.18, "overshot": 0.4,
                                                                 "missed": 0.1234, "failed_distance": None,  # a null
                                                                 "episodes_goal0": 1.0},
                                                    "contacts": {"touched_success": {"episodes": 0.18, "end": 0.8,
                                                                                     "first_step": 21.0, "still": 0.0,
                                                                                     "swept": None},
                                                                 "touched_failure": {"episodes": 0.0}}}))
    (run / "starts.jsonl").write_text("".join(json.dumps({"start": k, "cycle": c, "cpu": cpu, "cpu_capability": cap}) + "\n"
                                              for k, c, cpu, cap in [("new", 0, "Xeon", "AVX512"),
                                                                     ("resumed", 3, "EPYC", "AVX2"),
                                                                     ("resumed", 5, "Xeon", "AVX512")]))
    s = recipe("summarize_runs").summarize(run)
    assert s["machines"] == "Xeon (AVX512); EPYC (AVX2)"                 # each machine once, in start order
    assert (s["cycles"], s["episodes"], s["hgg_stop"], s["penalty_from"], s["full_eta_from"]) == (6, 300, 3, 4, 5)
    assert (s["best_test"], s["best_cycle"], s["cpu_min_to_best"], s["wall_min_to_best"]) == (0.5, 4, 4.0, 8.0)
    assert s["best_test_N0"] == 0.2                                     # the best test's own N = 0, not the best N = 0
    assert (s["reached_cycle"], s["reached_episodes"], s["wall_min_to_reached"]) == (6, 300, 12.0)
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "reach_line": [0.2, 0.8, 0.8]}))   # the run's own line
    assert recipe("summarize_runs").summarize(run)["reached_cycle"] == 4
    (run / "config.json").write_text(json.dumps({**cfg, "task": {"name": "FetchPush"}}))    # no line: none
    assert recipe("summarize_runs").summarize(run)["reached_cycle"] is None
    (run / "config.json").write_text(json.dumps(cfg))
    assert (s["eval_success_N0"], s["eval_collision_steps"], s["eval_cycle"]) == (0.3, 2.5, 4)
    assert (s["collect_s"], s["test_wall_s"], s["update_s"]) == (13.5, 25.0, None)   # no update log: None
    assert (s["out_overshot"], s["out_missed"], s["out_failed_distance"]) == (0.4, 0.123, None)
    assert "out_episodes_goal0" not in s
    assert (s["touch_episodes"], s["touch_end"], s["touch_first_step"], s["touch_swept"]) == (0.18, 0.8, 21.0, None)
    assert "touch_still" not in s                                       # not one of the columns
    w = recipe("summarize_runs").summarize(run, cycles=(3, 4))            # the breakdown over cycles 3..4 only
    assert (w["collect_s"], w["test_wall_s"], w["best_cycle"]) == (13.5, 30.0, 4)     # (13 + 14) / 2; the rest as before
    assert (w["test_count"], w["test_success_mean"], w["test_N0_mean"]) == (1, 0.5, 0.2)  # the test of cycle 4 only
    assert w["test_untouched_mean"] is None and "test_N0_mean" not in s                 # not logged; only with cycles
    w = recipe("summarize_runs").summarize(run, cycles=(1, 6))
    assert (w["test_count"], w["test_success_mean"], w["test_N0_mean"]) == (3, round(1.1 / 3, 3), 0.2)
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "summarize_runs.py"), str(tmp_path / "runs")],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    table, last = p.stdout.strip().splitlines()[:-1], p.stdout.strip().splitlines()[-1]
    assert len(table) == 3 and "| 0.30 |" in table[2]
    assert json.loads(last)[0]["best_cycle"] == 4
    assert "out_overshot" not in table[0]                               # the outcome columns only when asked
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "summarize_runs.py"), str(tmp_path / "runs"),
                        "--cycles", "3", "6"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    header, row = p.stdout.splitlines()[0].split(" | "), p.stdout.splitlines()[2].split(" | ")
    assert (row[header.index("test_count")], row[header.index("test_N0_mean")]) == ("2", "0.30")   # cycles 4 and 6
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "summarize_runs.py"), str(tmp_path / "runs"),
                        "--outcomes"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    header, row = p.stdout.splitlines()[0].split(" | "), p.stdout.splitlines()[2].split(" | ")
    assert row[header.index("out_overshot")] == "0.40" and row[header.index("out_wrong_goal")] == "-"
    assert row[header.index("out_failed_distance")] == "-" and "touch_end" not in header
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "summarize_runs.py"), str(tmp_path / "runs"),
                        "--contacts"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    header, row = p.stdout.splitlines()[0].split(" | "), p.stdout.splitlines()[2].split(" | ")
    assert row[header.index("touch_end")] == "0.80" and row[header.index("touch_pushed")] == "-"


def test_summary_of_a_fork_leaves_the_sources_onsets_out(tmp_path, recipe):
    run = tmp_path / "fork" / "seed0"
    run.mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"task": {"name": "FetchMovingObstacle"}, "seed": 0, "episodes": 50,
                                                 "fork_from": "runs/x/seed0/latest-000140",
                                                 "method": {"name": "bbox_hgg", "eta": -5.0, "hgg": True}}))
    _write(run, "counters/env_steps", {141: 1.0, 142: 2.0})
    _write(run, "train/hgg_active", {141: 0.0, 142: 0.0})       # stopped in the source run, before the fork
    _write(run, "train/eta", {141: -5.0, 142: -5.0})
    _write(run, "test/success", {142: 0.5})
    s = recipe("summarize_runs").summarize(run)
    assert (s["hgg_stop"], s["penalty_from"], s["full_eta_from"]) == (None, None, None)
    assert s["forked_from"].endswith("latest-000140") and s["best_cycle"] == 142
    assert s["machines"] is None                                        # a run from before starts.jsonl


@pytest.mark.slow
def test_the_first_tag_a_run_has_and_the_mean_over_runs(tmp_path, recipe):
    """--tag A B: each run's first evaluation among the tags; --mean: the seeds' mean (population std) row."""
    for seed, files in ((0, {"latest-000010": 0.2, "best": 0.9}), (1, {"best": 0.6})):
        run = tmp_path / f"seed{seed}"
        run.mkdir()
        (run / "config.json").write_text(json.dumps({"task": {"name": "FetchPush"}, "seed": seed, "episodes": 50,
                                                     "method": {"name": "her", "eta": -1.0, "hgg": False}}))
        _write(run, "test/success", {1: 0.5})
        for tag, n0 in files.items():
            (run / f"eval-{tag}.json").write_text(json.dumps({"success_N0": n0, "success_N2": n0 + 0.1,
                                                              "success_N4": n0 + 0.2}))
    s = recipe("summarize_runs")
    rows = [s.summarize(tmp_path / f"seed{k}", ("latest-000010", "best")) for k in (0, 1)]
    assert [(r["eval_tag"], r["eval_success_N0"]) for r in rows] == [("latest-000010", 0.2), ("best", 0.6)]
    m = s.mean_of_evals(rows + [s.summarize(tmp_path / "seed0", "missing")])      # a run without it is left out
    assert m["runs"] == 2 and (m["eval_success_N0"], m["std_success_N0"], m["eval_success_N4"]) == (0.4, 0.2, 0.6)
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "summarize_runs.py"), str(tmp_path), "--tag",
                        "latest-000010", "best", "--mean"], capture_output=True, text=True, timeout=60)
    assert p.returncode == 0, p.stderr
    assert "over 2 evaluated runs: 0.40 (0.20) / 0.50 (0.20) / 0.60 (0.20)" in p.stdout
    assert json.loads(p.stdout.strip().splitlines()[-1])["mean"]["eval_success_N2"] == 0.5
