"""recipes/benchmark.py ab on synthetic run folders (TorchRL CSVLogger layout: <run>/log/scalars/<name>.csv)."""
from __future__ import annotations

import json
import shutil

import pytest


def write_run(run, task="FetchMovingObstacle", eval_every=2, tests=None, eval_best=None, reach=None):
    """tests: {cycle: {"success_N0": .., "success_N2": .., "success_N4": .., "outcome_untouched": ..}}."""
    (run / "log" / "scalars" / "test").mkdir(parents=True)
    cfg = {"task": {"name": task}, "seed": int(run.name.removeprefix("seed").split(".")[0]), "eval_every": eval_every}
    if reach is not None:
        cfg["reach_line"] = reach
    (run / "config.json").write_text(json.dumps(cfg))
    names = sorted({k for v in tests.values() for k in v})
    for name in names + ["success"]:
        rows = [(c, v.get(name, v.get("success_N4"))) for c, v in sorted(tests.items())
                if name in v or name == "success"]
        (run / "log" / "scalars" / "test" / f"{name}.csv").write_text("".join(f"{c},{x}\n" for c, x in rows))
    if eval_best is not None:
        (run / "eval-best.json").write_text(json.dumps({"checkpoint": "best-000010", **eval_best}))


def t(n0, n2, n4, untouched=None):
    out = {"success_N0": n0, "success_N2": n2, "success_N4": n4}
    if untouched is not None:
        out["outcome_untouched"] = untouched
    return out


@pytest.fixture
def folder(tmp_path):
    a, b = tmp_path / "ab" / "ddpg", tmp_path / "ab" / "td3"
    # ddpg seed0: reaches the line at cycle 6, then parks over cycles 10-14 (3 tests -> 6 cycles), final 0
    write_run(a / "seed0", tests={2: t(0.1, 0.2, 0.2, 0.0), 4: t(0.5, 0.8, 0.9, 0.1), 6: t(0.85, 0.95, 0.95, 0.0),
                                  8: t(0.7, 0.9, 0.9, 0.4), 10: t(0.0, 0.0, 0.0, 0.9), 12: t(0.0, 0.0, 0.0, 1.0),
                                  14: t(0.0, 0.0, 0.0, 0.8)},
              eval_best={"success_N0": 0.9, "success_N2": 0.96, "success_N4": 0.97})
    # ddpg seed1: never at the line (N = 2 at 0.9 is not > 0.9), no eval: best from the per-cycle tests
    write_run(a / "seed1", tests={2: t(0.8, 0.9, 0.95, 0.0), 4: t(0.6, 0.7, 0.7, 0.0)})
    # td3 seed0 and seed1 reach; seed 2 never; seed 1's logs miss the outcome
    write_run(b / "seed0", tests={c: t(0.9, 0.95, 0.96, 0.0) for c in range(2, 22, 2)})
    write_run(b / "seed1", tests={c: {k: v for k, v in t(0.82, 0.92, 0.92).items()} for c in (2, 4)})
    write_run(b / "seed10", tests={2: t(0.2, 0.3, 0.3, 0.6)})
    write_run(b / "lost" / "seed1.1", tests={2: t(0.0, 0.0, 0.0, 1.0)})   # an attempt lost with its machine
    (tmp_path / "ab" / "notes").mkdir()                       # a folder without runs is no arm
    return tmp_path / "ab"


def test_ab_per_seed_figures(recipe, folder):
    bench = recipe("benchmark")
    out = bench.ab(folder)
    assert list(out["arms"]) == ["ddpg", "td3"]
    s0, s1 = out["seeds"]["ddpg"]
    assert s0["reached"] == 6 and s0["line_logged"]
    assert (s0["best_N0"], s0["best_N2"], s0["best_N4"]) == (0.9, 0.96, 0.97) and s0["best_source"].startswith("eval-best")
    assert s0["final_N0"] == pytest.approx((0.85 + 0.7 + 0 + 0 + 0) / 5)        # the last 5 of 7 tests
    assert s0["longest_parked"] == 6                                             # tests 10, 12, 14: 14 - 10 + 2
    assert s0["gap_N0"] == pytest.approx(0.9 - 0.31)
    assert s1["reached"] is None and s1["best_source"] == "test of cycle 2" and s1["best_N0"] == 0.8
    assert s1["final_N0"] == pytest.approx(0.7) and s1["final_tests"] == 2
    assert s1["longest_parked"] == 0
    t0, t1, t10 = out["seeds"]["td3"]                                            # seed10 sorts after seed1
    assert (t0["seed"], t1["seed"], t10["seed"]) == (0, 1, 10)
    assert t0["reached"] == 2 and t0["gap_N0"] == pytest.approx(0.0)
    assert t1["reached"] == 2 and t1["longest_parked"] is None
    assert t10["reached"] is None and t10["longest_parked"] == 2


def test_ab_arm_summary_and_choice(recipe, folder, capsys):
    bench = recipe("benchmark")
    out = bench.main(["ab", str(folder)])
    last = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert last == out["arms"]
    assert last["td3"] == {"chosen": True, "task": "FetchMovingObstacle", "seeds": 3, "complete_seeds": 0,
                           "lost_attempts": 1, "reached": 2, "reached_cycles": [2, 2],
                           "final_N0_gap": pytest.approx(round(((0.9 - 0.9) + (0.82 - 0.82) + 0.0) / 3, 4)),
                           "longest_parked_cycles": 2}
    assert last["ddpg"]["chosen"] is False and last["ddpg"]["reached"] == 1 and last["ddpg"]["lost_attempts"] == 0
    assert last["ddpg"]["final_N0_gap"] == pytest.approx(round(((0.9 - 0.31) + (0.8 - 0.7)) / 2, 4))
    assert last["ddpg"]["longest_parked_cycles"] == 6
    with pytest.raises(SystemExit) as e:                     # no budget in these configs: no seed is complete
        bench.main(["ab", str(folder), "--complete", "1"])
    assert e.value.code == 1 and "the A/B is not complete" in capsys.readouterr().err


def test_ab_chosen_elsewhere_marks_that_arm_instead_of_the_rule(recipe, folder, capsys):
    """--chosen: a later step of an A/B on another task runs the choice made before; the rule does not choose."""
    bench = recipe("benchmark")
    out = bench.main(["ab", str(folder), "--chosen", "ddpg"])
    assert {a: s["chosen"] for a, s in out["arms"].items()} == {"ddpg": True, "td3": False}   # the rule: td3
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1])["ddpg"]["chosen"] is True
    assert out["arms"]["td3"]["reached"] == 2                       # the figures are the same as without it
    with pytest.raises(SystemExit, match="--chosen sac: no such arm"):
        bench.main(["ab", str(folder), "--chosen", "sac"])


def test_ab_complete_seeds_ran_their_budget_and_were_evaluated(recipe, tmp_path, capsys):
    bench = recipe("benchmark")
    for arm, seed, last, ev in (("ddpg", 0, 10, True), ("ddpg", 1, 10, False), ("td3", 0, 8, True),
                                ("td3", 1, 10, True)):
        run = tmp_path / arm / f"seed{seed}"
        write_run(run, tests={c: t(0.5, 0.6, 0.7, 0.0) for c in range(2, last + 1, 2)},
                  eval_best={"success_N0": 0.5, "success_N2": 0.6, "success_N4": 0.7} if ev else None)
        cfg = json.loads((run / "config.json").read_text())
        (run / "config.json").write_text(json.dumps({**cfg, "max_cycles": 10, "cycles": 20,
                                                     "task": {**cfg["task"], "epochs": 30}}))
    out = bench.main(["ab", str(tmp_path), "--complete", "1"])          # one complete seed per arm: passes
    assert {a: s["complete_seeds"] for a, s in out["arms"].items()} == {"ddpg": 1, "td3": 1}
    with pytest.raises(SystemExit):
        bench.main(["ab", str(tmp_path), "--complete", "2"])


def test_ab_arms_from_named_folders(recipe, folder, tmp_path, capsys):
    """--arm NAME=FOLDER: arms from any folders of seed<k> runs (an archived config beside an A/B arm)."""
    bench = recipe("benchmark")
    before = tmp_path / "explorations" / "bbox_hgg-abc123"           # a config's archived seeds, no lost/ folder
    write_run(before / "seed3", tests={2: t(0.1, 0.1, 0.1, 0.0), 4: t(0.9, 0.95, 0.95, 0.0)})
    write_run(before / "seed4", tests={2: t(0.1, 0.1, 0.1, 0.0)})
    out = bench.main(["ab", "--arm", f"before={before}", "--arm", f"after={folder / 'td3'}"])
    assert list(out["arms"]) == ["before", "after"]                  # in the order given
    assert out["arms"]["before"]["reached_cycles"] == [4] and out["arms"]["before"]["lost_attempts"] == 0
    assert out["arms"]["after"]["reached_cycles"] == [2, 2] and out["arms"]["after"]["lost_attempts"] == 1
    assert out["seeds"]["after"] == bench.ab(folder)["seeds"]["td3"]   # the same figures as within the A/B
    assert "| after | FetchMovingObstacle | 3 | 2 (at 2, 2) |" in capsys.readouterr().out
    for argv, match in ((["ab"], "either the A/B's folder or its arms"),
                        (["ab", str(folder), "--arm", f"a={before}"], "not both"),
                        (["ab", "--arm", str(before)], "NAME=FOLDER"),
                        (["ab", "--arm", f"a={before}", "--arm", f"a={before}"], "distinct names"),
                        (["ab", "--arm", f"a={tmp_path / 'nowhere'}"], "arm a: no folder")):
        with pytest.raises(SystemExit, match=match):
            bench.main(argv)


def test_ab_ties_go_to_the_smaller_final_gap_and_errors(recipe, tmp_path):
    bench = recipe("benchmark")
    for arm, final in (("a", 0.5), ("b", 0.85)):               # both reach at cycle 2; b keeps more
        write_run(tmp_path / "x" / arm / "seed0", tests={2: t(0.9, 0.95, 0.95, 0.0), 4: t(final, final, final, 0.0)})
    arms = bench.ab(tmp_path / "x")["arms"]
    assert arms["a"]["reached"] == arms["b"]["reached"] == 1
    assert arms["b"]["chosen"] and not arms["a"]["chosen"]
    (tmp_path / "empty").mkdir()
    with pytest.raises(SystemExit, match="no <arm>/seed<k>/"):
        bench.main(["ab", str(tmp_path / "empty")])
    write_run(tmp_path / "x" / "a" / "seed1", task="FetchSlideObstacle", tests={2: t(0.3, 0.3, 0.3)})
    with pytest.raises(SystemExit, match="mixes tasks"):
        bench.main(["ab", str(tmp_path / "x")])


def test_ab_own_reach_line_and_slide(recipe, tmp_path):
    bench = recipe("benchmark")
    write_run(tmp_path / "y" / "arm" / "seed3", task="FetchPush", reach=[0.5, 0.5, 0.5],
              tests={2: t(0.4, 0.6, 0.6), 4: t(0.5, 0.5, 0.5)})
    write_run(tmp_path / "y" / "other" / "seed0", task="FetchPush", tests={2: t(1.0, 1.0, 1.0)})  # no line
    out = bench.ab(tmp_path / "y")
    assert out["seeds"]["arm"][0]["reached"] == 4
    assert out["seeds"]["other"][0]["reached"] is None and not out["seeds"]["other"][0]["line_logged"]


# --- summary: the protocol's tables ---------------------------------------------------------------------------
def write_protocol_run(run, task, best, final, last=150, budget=150, eval_seed=20261224, episodes=300,
                       learner="ddpg"):
    (run / "log" / "scalars" / "test").mkdir(parents=True)
    cfg = {"task": {"name": task, "epochs": 30}, "cycles": 20, "max_cycles": budget,
           "seed": int(run.name.removeprefix("seed").split(".")[0]), "learner": {"name": learner}}
    (run / "config.json").write_text(json.dumps(cfg))
    (run / "log" / "scalars" / "test" / "success.csv").write_text(f"2,0.1\n{last},0.5\n")
    for tag, fig in (("best", best), ("latest", final)):
        if fig is not None:
            (run / f"eval-{tag}.json").write_text(json.dumps({
                "checkpoint": f"{tag}-000100", "episodes": episodes, "eval_seed": eval_seed,
                **{f"success_N{n}": v for n, v in zip((0, 2, 4), fig)}}))


def test_summary_counts_whole_evaluated_runs_and_gives_t_intervals(recipe, tmp_path, capsys):
    bench = recipe("benchmark")
    root = tmp_path / "benchmark"
    b = root / "FetchMovingObstacle" / "bbox_hgg"
    write_protocol_run(b / "seed201", "FetchMovingObstacle", (0.8, 0.95, 0.96), (0.7, 0.9, 0.9), last=152, budget=152)
    write_protocol_run(b / "seed202", "FetchMovingObstacle", (0.9, 0.97, 0.98), (0.9, 0.95, 0.95), last=152, budget=152)
    write_protocol_run(b / "seed203", "FetchMovingObstacle", (1.0, 0.99, 1.0), (0.5, 0.6, 0.6), last=152, budget=152)
    write_protocol_run(b / "seed204", "FetchMovingObstacle", (0.2, 0.2, 0.2), None, last=80, budget=152)   # unfinished
    write_protocol_run(b / "seed205", "FetchMovingObstacle", (0.9, 0.9, 0.9), (0.9, 0.9, 0.9), last=152, budget=152,
                       eval_seed=20261213, episodes=100)                          # the old development set
    write_protocol_run(b / "lost" / "seed202.1", "FetchMovingObstacle", (0.0, 0.0, 0.0), None, last=40, budget=152)
    h = root / "FetchMovingObstacle" / "hgg"
    write_protocol_run(h / "seed201", "FetchMovingObstacle", (0.1, 0.2, 0.3), (0.0, 0.1, 0.1), last=152, budget=152)
    out = bench.summary(root)
    f = out["tasks"]["FetchMovingObstacle"]["bbox_hgg"]
    assert f["seeds"] == [201, 202, 203] and f["budget_cycles"] == 152
    assert f["eval_seed"] == 20261224 and f["eval_episodes"] == 300
    assert f["best"]["N0"] == pytest.approx(0.9) and f["final"]["N2"] == pytest.approx((0.9 + 0.95 + 0.6) / 3, abs=1e-4)
    assert f["sd"]["best"]["N0"] == pytest.approx(0.1)
    lo, hi = f["ci95_N0"]
    assert lo == pytest.approx(0.9 - 4.3027 * 0.1 / 3 ** 0.5, abs=1e-3) and hi == pytest.approx(1.8 - lo, abs=1e-4)
    assert f["meets_paper"] is True                      # 0.90 >= 0.80, 0.97 > 0.90, 0.98 > 0.90
    assert set(f["not_counted"]) == {"204", "205"}
    assert "ran 80 of 152 cycles" in f["not_counted"]["204"] and "no eval-latest.json" in f["not_counted"]["204"]
    assert "100 episodes of seed 20261213" in f["not_counted"]["205"]
    assert f["lost_attempts"] == 1                       # seed 202's first attempt, lost with its machine
    g = out["tasks"]["FetchMovingObstacle"]["hgg"]
    assert g["seeds"] == [201] and g["ci95_N0"] is None and g["sd"]["best"]["N0"] is None
    assert g["meets_paper"] is False and g["lost_attempts"] == 0
    out = bench.main(["summary", str(root)])
    printed = capsys.readouterr().out
    last = json.loads(printed.strip().splitlines()[-1])
    assert set(last) == {"FetchMovingObstacle"} and set(last["FetchMovingObstacle"]) == {"bbox_hgg", "hgg"}
    assert {"seeds", "budget_cycles", "eval_seed", "eval_episodes", "best", "final", "ci95_N0"} <= set(
        last["FetchMovingObstacle"]["bbox_hgg"])
    assert "### FetchMovingObstacle" in printed and "| bbox_hgg | 3 | 152 |" in printed
    assert any(line.startswith("| bbox_hgg | 3 |") and line.endswith("| 1 |") for line in printed.splitlines())


def test_summary_refuses_an_empty_or_mixed_folder(recipe, tmp_path):
    bench = recipe("benchmark")
    with pytest.raises(SystemExit, match="no <task>/<method>/seed<k>/"):
        bench.main(["summary", str(tmp_path)])
    write_protocol_run(tmp_path / "FetchMovingCom" / "bbox_hgg" / "seed201", "FetchSlideObstacle", (0, 0, 0), (0, 0, 0))
    with pytest.raises(SystemExit, match="holds runs of"):
        bench.main(["summary", str(tmp_path)])


def test_diagnosis_series_rows_beside_the_nearest_test(recipe, tmp_path, capsys):
    bench = recipe("benchmark")
    run = tmp_path / "ddpg" / "seed101"
    write_run(run, tests={2: t(0.1, 0.2, 0.3, 0.9), 4: t(0.5, 0.6, 0.7, 0.2)})
    (run / "diagnosis").mkdir()
    sample = {"checkpoints": {
        "latest-000004": {"cycle": 4, "critic": {"all": {"episodes": 20, "q_pi_minus_still": 0.1, "still_preferred": 0.2},
                                                 "parked": {"episodes": 5, "still_preferred": 0.6, "q0_pi": -14.0,
                                                            "return": -43.0},
                                                 "crossing_success": {"episodes": 0}},
                          "replay": {"her_goal_is_start": 0.02, "untouched_rows": 0.01, "untouched_buffer": 0.3,
                                     "newest_rows": 0.1, "newest_buffer": 0.05},
                          "moved_since": {"from": "latest-000003", "actor": 0.12, "critic": 0.08}},
        "latest-000003": {"cycle": 3, "critic": {}, "replay": {}}}}
    (run / "diagnosis" / "cycle000004.json").write_text(json.dumps(sample))
    (run / "diagnosis" / "cycle000003.json").write_text(json.dumps({"checkpoints": {"latest-000003": {"cycle": 3}}}))
    parked_run = tmp_path / "ddpg" / "seed102"                  # a second seed, parked at its sample
    write_run(parked_run, tests={2: t(0.0, 0.0, 0.0, 1.0)})
    (parked_run / "diagnosis").mkdir()
    (parked_run / "diagnosis" / "cycle000002.json").write_text(json.dumps({"checkpoints": {"latest-000002": {
        "cycle": 2, "critic": {"all": {"episodes": 20, "q_pi_minus_still": -0.01},
                               "parked": {"episodes": 20, "q0_pi": -50.0, "return": -43.0}},
        "replay": {"untouched_rows": 0.005, "untouched_buffer": 0.5, "newest_rows": 0.0, "newest_buffer": 0.01}}}}))
    out = bench.main(["diagnosis", str(tmp_path)])
    rows = out["runs"]["ddpg"]["101"]
    assert [r["cycle"] for r in rows] == [3, 4]
    assert rows[0]["test"] == pytest.approx(0.3) and rows[0]["test_untouched"] == pytest.approx(0.9)  # cycle 2's
    assert rows[0]["state"] is None                                   # a sample without its critic's figures
    r = rows[1]
    assert r["test"] == pytest.approx(0.7) and r["still_preferred_parked"] == 0.6 and r["actor_moved"] == 0.12
    assert r["untouched_rows"] == 0.01 and r["untouched_buffer"] == 0.3
    assert r["q0_bias_parked"] == pytest.approx(29.0) and r["q0_bias_crossing"] is None
    assert r["state"] == "succeeding"                                 # 5 of 20 parked; the test 0.7
    groups = out["groups"]["ddpg"]
    assert set(groups) == {"succeeding", "parked"}
    assert groups["succeeding"]["samples"] == 1 and groups["succeeding"]["seeds"] == ["101"]
    assert groups["succeeding"]["untouched_draw_ratio"] == pytest.approx(0.01 / 0.3)
    assert groups["succeeding"]["newest_draw_ratio"] == pytest.approx(2.0)
    p = groups["parked"]
    assert p["seeds"] == ["102"] and p["q0_bias_parked"] == pytest.approx(-7.0)
    assert p["untouched_draw_ratio"] == pytest.approx(0.01) and p["newest_draw_ratio"] == 0.0
    assert p["actor_moved"] is None                                   # no sample of the group has it
    printed = capsys.readouterr().out.strip().splitlines()
    assert json.loads(printed[-1]) == out
    assert any(line.startswith("| ddpg | parked | 1 (1) | -0.010 |") for line in printed)
    assert out["churn"]["ddpg"]["102"] == {"first_at_level": None, "tests_after": 0, "drops": 0, "late_swing": None}
    assert out["churn"]["ddpg"]["101"]["first_at_level"] is None      # its best test is 0.7
    later = bench.main(["diagnosis", str(tmp_path), "--from-cycle", "3"])
    assert later["groups_from_cycle"] == 3 and set(later["groups"]["ddpg"]) == {"succeeding"}   # cycle 2 left out
    assert later["runs"] == out["runs"]
    with pytest.raises(SystemExit, match="diagnose_live.sh"):
        bench.main(["diagnosis", str(tmp_path / "ddpg")])
    for name in ("seed102.1", "seed9.1"):                        # attempts lost with their machine (lost/)
        shutil.copytree(parked_run, tmp_path / "arm" / "lost" / name)
    lost = bench.diagnosis(tmp_path / "arm")
    assert list(lost["runs"]["lost"]) == ["9.1", "102.1"] and lost["groups"]["lost"]["parked"]["seeds"] == ["9.1", "102.1"]


def test_churn_counts_the_drops_after_the_first_test_at_the_level(recipe, tmp_path):
    bench = recipe("benchmark")
    run = tmp_path / "seed1"
    # success (N4 stands for it): 0.2, 0.9 (first >= 0.8), 0.5 (0.4 below 0.9: a drop), 0.7, 1.0, 0.6 (a drop)
    values = [0.2, 0.9, 0.5, 0.7, 1.0, 0.6]
    write_run(run, tests={2 * (i + 1): t(0, 0, v) for i, v in enumerate(values)})
    c = bench.churn(run)
    assert c["first_at_level"] == 4 and c["tests_after"] == 4 and c["drops"] == 2
    assert c["late_swing"] == pytest.approx((0.7 + 0.4 + 0.2 + 0.3 + 0.4) / 5)


def write_arm(arm, kinds, budget=4):
    """Complete seeds (ran ``budget`` cycles, evaluated) of kinds ``good`` (at the line, final = best), ``gap`` (at
    the line, then a test 0.55 lower: final gap 0.275) and ``never`` (never at the line)."""
    tests = {"good": {2: t(0.85, 0.95, 0.95, 0.0), 4: t(0.85, 0.95, 0.95, 0.0)},
             "gap": {2: t(0.85, 0.95, 0.95, 0.0), 4: t(0.3, 0.4, 0.4, 0.0)},
             "never": {2: t(0.1, 0.1, 0.1, 0.0), 4: t(0.1, 0.1, 0.1, 0.0)}}
    for seed, kind in enumerate(kinds, start=101):
        run = arm / f"seed{seed}"
        best = tests[kind][2]
        write_run(run, tests=tests[kind], eval_best={f"success_N{n}": best[f"success_N{n}"] for n in (0, 2, 4)})
        cfg = json.loads((run / "config.json").read_text())
        (run / "config.json").write_text(json.dumps({**cfg, "max_cycles": budget}))


def test_choice_takes_the_first_ab_when_it_meets_the_targets_else_the_second(recipe, tmp_path, capsys):
    bench = recipe("benchmark")
    first, second = tmp_path / "ab" / "T", tmp_path / "ab2" / "T"
    write_arm(first / "ddpg", ["good"] * 6)
    write_arm(first / "td3", ["good"] * 3 + ["never"] * 3)
    out = bench.main(["choice", str(first), str(second)])
    assert out["first"] == {"folder": str(first), "arm": "ddpg", "met_targets": True}
    assert out["overrides"] == ["learner=ddpg"] and out["second"] is None
    assert "chosen: learner=ddpg" in capsys.readouterr().out

    shutil.rmtree(first / "ddpg")
    write_arm(first / "ddpg", ["gap"] * 2 + ["good"] * 4)               # 6 at the line, gap 0.092 > 0.05
    out = bench.main(["choice", str(first)])
    assert out["first"]["arm"] == "ddpg" and not out["first"]["met_targets"] and out["overrides"] is None
    assert "none yet" in capsys.readouterr().out

    write_arm(second / "ddpg", ["good"] * 3 + ["never"] * 3)
    write_arm(second / "ddpg_starved_uniform", ["good"] * 5)             # 5 seeds of 6: not complete
    with pytest.raises(SystemExit, match="ab2/T is not complete"):
        bench.main(["choice", str(first), str(second)])
    shutil.rmtree(second / "ddpg_starved_uniform")
    write_arm(second / "ddpg_starved_uniform", ["good"] * 6)
    out = bench.main(["choice", str(first), str(second)])
    assert out["second"] == {"folder": str(second), "arm": "ddpg_starved_uniform", "met_targets": True}
    assert out["arm"] == "ddpg_starved_uniform" and out["overrides"] == ["learner=ddpg", "replay=starved_uniform"]
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == out

    (second / "td3").mkdir()                                             # arms that are not the first's choice
    with pytest.raises(SystemExit, match="should be ddpg and ddpg_starved_uniform"):
        bench.main(["choice", str(first), str(second)])
    incomplete = tmp_path / "ab3" / "T"                                 # the first A/B is needed complete
    write_arm(incomplete / "ddpg", ["good"] * 5)
    write_arm(incomplete / "td3", ["good"] * 6)
    with pytest.raises(SystemExit, match="ab3/T is not complete"):
        bench.main(["choice", str(incomplete)])


def _average_logs(run, tests, eval_best):
    """Add an average of the actor's tests (test_average/) and its best evaluation to a run written by write_run."""
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "average_cycles": 5}))
    d = run / "log" / "scalars" / "test_average"
    d.mkdir(parents=True)
    for name in ("success_N0", "success_N2", "success_N4", "success"):
        src = name if name != "success" else "success_N4"
        d.joinpath(f"{name}.csv").write_text("".join(f"{c},{v[src]}\n" for c, v in sorted(tests.items())))
    (run / "eval-best_average.json").write_text(json.dumps({"checkpoint": "best_average-000004", **eval_best}))


def test_a_run_that_tests_the_average_gives_a_paired_arm(recipe, tmp_path):
    bench = recipe("benchmark")
    arm = tmp_path / "ab3" / "ddpg"
    write_run(arm / "seed1", tests={2: t(0.9, 0.95, 0.95, 0.0), 4: t(0.3, 0.4, 0.4, 0.0)},
              eval_best={"success_N0": 0.9, "success_N2": 0.95, "success_N4": 0.95})
    _average_logs(arm / "seed1", {2: t(0.5, 0.6, 0.6), 4: t(0.85, 0.95, 0.95)},
                  {"success_N0": 0.8, "success_N2": 0.93, "success_N4": 0.94})
    write_run(arm / "seed2", tests={2: t(0.1, 0.1, 0.1)})       # a run without the average: no paired row
    out = bench.ab(tmp_path / "ab3")
    assert list(out["arms"]) == ["ddpg", "ddpg_average"]
    live, avg = out["seeds"]["ddpg"][0], out["seeds"]["ddpg_average"][0]
    assert (live["policy"], avg["policy"]) == ("live", "average") and len(out["seeds"]["ddpg_average"]) == 1
    assert live["reached"] == 2 and avg["reached"] == 4
    assert avg["best_source"] == "eval-best_average (best_average-000004)" and avg["best_N0"] == 0.8
    assert avg["final_N0"] == pytest.approx((0.5 + 0.85) / 2) and avg["longest_parked"] is None
    assert live["final_N0"] == pytest.approx(0.6)


def test_choice_asks_the_third_ab_for_the_actor_when_the_second_s_arm_misses(recipe, tmp_path, capsys):
    bench = recipe("benchmark")
    first, second, third = (tmp_path / d / "T" for d in ("ab", "ab2", "ab3"))
    write_arm(first / "ddpg", ["gap"] * 2 + ["good"] * 4)
    write_arm(first / "td3", ["never"] * 6)
    write_arm(second / "ddpg", ["gap"] * 2 + ["good"] * 4)
    write_arm(second / "ddpg_starved_uniform", ["gap"] * 3 + ["good"] * 3)
    out = bench.main(["choice", str(first), str(second)])
    assert out["arm"] == "ddpg" and out["overrides"] == ["learner=ddpg"] and out["tested"] is None
    assert "the actor to test and ship not yet" in capsys.readouterr().out
    write_arm(third / "ddpg", ["gap"] * 6)                    # live: 6 at the line with a gap
    for run in sorted((third / "ddpg").iterdir()):           # the average: 6 at the line, no gap
        _average_logs(run, {c: t(0.9, 0.95, 0.96, 0.0) for c in (2, 4)},
                      {"success_N0": 0.9, "success_N2": 0.95, "success_N4": 0.96})
    out = bench.main(["choice", str(first), str(second), str(third)])
    assert out["third"] == {"folder": str(third), "arm": "ddpg_average", "met_targets": True}
    assert out["overrides"] == ["learner=ddpg", "average=five_cycles"] and out["tested"] == "average"
    assert "testing and shipping the average actor" in capsys.readouterr().out
    (third / "td3").mkdir()
    with pytest.raises(SystemExit, match="third A/B's runs should be in"):
        bench.main(["choice", str(first), str(second), str(third)])
    out = bench.main(["choice", str(first), str(second)])              # unchanged without the third
    assert out["third"] is None and out["tested"] is None


def test_summary_reports_a_run_that_kept_the_average_by_the_average_s_evaluations(recipe, tmp_path):
    bench = recipe("benchmark")
    run = tmp_path / "benchmark" / "FetchMovingObstacle" / "bbox_hgg" / "seed201"
    write_protocol_run(run, "FetchMovingObstacle", (0.1, 0.1, 0.1), (0.1, 0.1, 0.1), last=152, budget=152)
    cfg = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**cfg, "average_cycles": 5}))
    row = bench.summary_seed(run, 20261224, 300)
    assert row["actor"] == "average" and not row["counted"]
    assert "no eval-best_average.json" in row["reason"] and "no eval-latest-average.json" in row["reason"]
    for tag, fig in (("best_average", 0.9), ("latest-average", 0.8)):
        (run / f"eval-{tag}.json").write_text(json.dumps({"checkpoint": "x", "episodes": 300, "eval_seed": 20261224,
                                                          **{f"success_N{n}": fig for n in (0, 2, 4)}}))
    row = bench.summary_seed(run, 20261224, 300)
    assert row["counted"] and row["best"]["N0"] == 0.9 and row["final"]["N0"] == 0.8


# --- ship: the protocol's shipping rule ------------------------------------------------------------------------
def test_ship_takes_the_highest_best_test_of_the_whole_runs_a_tie_to_the_lower_seed(recipe, tmp_path, capsys):
    bench = recipe("benchmark")
    root = tmp_path / "benchmark"
    b = root / "FetchMovingObstacle" / "bbox_hgg"

    def run(seed, tests, last_budget=6, run_dir=None):
        r = b / f"seed{seed}"
        write_run(r, tests={c: {"success_N4": v} for c, v in tests.items()})
        cfg = json.loads((r / "config.json").read_text())
        cfg |= {"max_cycles": last_budget, "run_dir": run_dir or f"runs/benchmark/FetchMovingObstacle/bbox_hgg/seed{seed}"}
        (r / "config.json").write_text(json.dumps(cfg))
        return r

    run(203, {2: 0.5, 4: 0.9, 6: 0.9})                  # 0.9 at cycle 4 (the first of equal ones)
    run(202, {2: 0.9, 4: 0.6, 6: 0.2})                  # ties with 203 at 0.9: the lower seed ships
    run(204, {2: 1.0, 4: 0.3})                          # higher, but unfinished (4 of 6 cycles): not a candidate
    run(205, {2: 0.1, 4: 0.2, 6: 0.3}, run_dir="/abs/../x")   # a run folder that is not a safe relative path
    write_run(root / "FetchMovingObstacle" / "hgg" / "seed201", tests={2: {"success_N4": 1.0}})   # another method
    (root / "FetchMovingObstacle" / "bbox_hgg" / "seed202" / "eval-best.json").write_text(
        json.dumps({"success_N0": 0.0, "success_N2": 0.0, "success_N4": 0.0}))   # held-out figures are never read
    out = bench.main(["ship", str(root)])
    printed = capsys.readouterr().out
    assert "provisional: 1 of 4 runs have not finished their budget" in printed
    last = json.loads(printed.strip().splitlines()[-1])
    f = last["FetchMovingObstacle"]
    assert last == out and (f["seed"], f["cycle"], f["test"], f["tag"]) == (202, 2, 0.9, "best")
    assert f["export"] == ("python recipes/export_policy.py run_dir=runs/benchmark/FetchMovingObstacle/bbox_hgg/seed202 "
                           "tag=best out=bbhgg/agents/FetchMovingObstacle")
    assert f["candidates"]["203"] == {"cycle": 4, "test": 0.9, "complete": True}
    assert f["candidates"]["204"]["complete"] is False and f["all_complete"] is False   # the pick is provisional
    assert bench.ship_candidate(b / "seed205")["run_dir"] is None
    # a run that kept the average ships the average's best checkpoint, ranked on the average's tests
    _average_logs(b / "seed205", {2: t(1.0, 1.0, 1.0), 4: t(0.2, 0.2, 0.2), 6: t(0.2, 0.2, 0.2)},
                  {"success_N0": 0.0, "success_N2": 0.0, "success_N4": 0.0})
    f = bench.ship(root)["FetchMovingObstacle"]
    assert (f["seed"], f["tag"], f["cycle"], f["test"]) == (205, "best_average", 2, 1.0)
    assert "run_dir='<the run folder of bbox_hgg/seed205>' tag=best_average" in f["export"]
    shutil.rmtree(b / "seed204")                             # every run finished: the pick is final
    assert bench.ship(root)["FetchMovingObstacle"]["all_complete"] is True
    out = bench.ship(root, method="hgg")["FetchMovingObstacle"]   # its one run has no budget: none is complete
    assert out["seed"] is None and "ran its whole budget" in out["reason"]
    with pytest.raises(SystemExit, match="no <task>/bbox_hgg/seed<k>/"):
        bench.main(["ship", str(tmp_path / "empty")])


# --- same_learning: a change that should leave learning as it was --------------------------------------------
def test_same_learning_passes_on_complete_seeds_that_all_reach_within_two_standard_errors(recipe, tmp_path, capsys):
    bench = recipe("benchmark")
    line, below = t(0.85, 0.95, 0.95), t(0.5, 0.8, 0.8)
    ev = {"success_N0": 0.9, "success_N2": 0.95, "success_N4": 0.95}

    def run(folder, seed, reach, last=10):
        r = folder / f"seed{seed}"
        write_run(r, tests={c: (line if reach is not None and c >= reach else below) for c in range(2, last + 1, 2)},
                  eval_best=ev)
        cfg = json.loads((r / "config.json").read_text())
        (r / "config.json").write_text(json.dumps({**cfg, "max_cycles": 10}))
        (r / "log" / "scalars" / "time").mkdir()
        rows = "".join(f"{c},{seed + c % 3}\n" for c in range(1, last + 1))    # time/update: seed + c % 3 seconds
        (r / "log" / "scalars" / "time" / "update.csv").write_text(rows)

    before, after = tmp_path / "before", tmp_path / "after"
    for seed, reach in ((1, 2), (2, 4), (3, 6), (4, None)):        # reached at 2, 4, 6: mean 4, sd 2
        run(before, seed, reach)
    run(after, 11, 6)
    run(after, 12, 8, last=8)                                     # not complete: budget 10, last test at 8
    out = bench.same_learning([before], [after], seeds=2)
    assert out["passed"] is None and "1 of the 2" in out["reason"]
    assert out["before"]["reached_cycles"] == [2, 4, 6] and out["before"]["mean"] == 4.0 and out["before"]["sd"] == 2.0
    assert out["threshold"] == round(4 + 2 * 2 / 2 ** 0.5, 2)     # 6.83
    run(after, 13, 6)
    out = bench.main(["same_learning", "--before", str(before), "--after", str(after), "--seeds", "2"])
    printed = capsys.readouterr().out
    assert json.loads(printed.strip().splitlines()[-1]) == out
    assert out["passed"] is True and out["after"]["reached_cycles"] == [6, 6, 8]
    assert out["after"]["update_seconds"] == {"11": 12.0, "12": 13.0, "13": 14.0}   # seed + the median of c % 3
    assert "after: median seconds of a cycle's updates per seed (timing: the host's load counts) 11: 12.0" in printed
    more = tmp_path / "more"                                      # a second --after folder is pooled, not dropped
    run(more, 21, 2)
    out = bench.main(["same_learning", "--before", str(before), "--after", str(after), "--after", str(more),
                      "--seeds", "2"])
    assert out["after"]["seeds_list"] == [11, 12, 13, 21] and out["after"]["reached_cycles"] == [2, 6, 6, 8]
    run(after, 14, 10)                                            # 3 complete: mean (6 + 6 + 10) / 3 = 7.3 > 6.83
    assert bench.same_learning([before], [after], seeds=2)["passed"] is False
    run(after, 15, None)                                          # a complete seed that never reaches: fails
    assert "never reached" in bench.same_learning([before], [after], seeds=2)["reason"]
    lone = tmp_path / "lone"
    run(lone, 1, 2)
    run(lone, 2, None)
    with pytest.raises(ValueError, match="no spread"):            # one before seed reached: no spread
        bench.same_learning([lone], [after])
    with pytest.raises(ValueError, match="no seed<k>/ run folders"):
        bench.same_learning([before / "seed1"], [after])            # a run folder, not a folder of runs


# --- repeat: does one run repeat another's logs? -----------------------------------------------------------------
def test_repeat_compares_every_series_but_the_timings_over_the_rows_both_have(recipe, tmp_path, capsys):
    bench = recipe("benchmark")
    a, b = tmp_path / "lost" / "seed1.1", tmp_path / "seed1"            # a lost attempt and its restart
    write_run(a, tests={2: t(0.1, 0.2, 0.3), 4: t(0.5, 0.6, 0.7)})
    write_run(b, tests={2: t(0.1, 0.2, 0.3)})                          # b stopped earlier: its rows are a's prefix
    for run, clock, loss in ((a, "1,10.0\n2,21.0\n", "1,0.5\n2,0.4\n"), (b, "1,12.5\n", "1,0.5\n")):
        (run / "log" / "scalars" / "time").mkdir()
        (run / "log" / "scalars" / "time" / "wall_clock.csv").write_text(clock)   # timings differ: not compared
        (run / "log" / "scalars" / "train").mkdir()
        (run / "log" / "scalars" / "train" / "success.csv").write_text(loss)
    out = bench.main(["repeat", str(a), str(b)])
    assert out["identical"] == out["series"] == 5 and not out["differences"] and out["last_cycle_compared"] == 1
    assert json.loads(capsys.readouterr().out.strip().splitlines()[-1]) == out
    (b / "log" / "scalars" / "test" / "success_N2.csv").write_text("2,0.25\n")   # one value off
    (b / "log" / "scalars" / "test" / "extra.csv").write_text("2,1\n")
    out = bench.repeat(a, b)
    assert out["identical"] == 4 and out["differences"] == {"test/success_N2.csv": {"row": 0, "a": "2,0.2", "b": "2,0.25"}}
    assert out["only_in"] == {"a": [], "b": ["test/extra.csv"]}
    with pytest.raises(ValueError, match="not a run folder"):
        bench.repeat(a, tmp_path)
