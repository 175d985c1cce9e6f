"""recipes/archive_runs.py: the small part of run folders copied, checkpoints left behind, plottable after."""
from __future__ import annotations

import json

import pytest


@pytest.fixture
def runs(tmp_path):
    run = tmp_path / "runs" / "benchmark" / "FetchMovingObstacle" / "bbox_hgg" / "seed0"
    (run / "log" / "scalars" / "test").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"task": {"name": "FetchMovingObstacle"}, "method": {"name": "bbox_hgg"},
                                                 "seed": 0, "run_dir": "runs/benchmark/FetchMovingObstacle/bbox_hgg/seed0"}))
    (run / "log" / "scalars" / "test" / "success.csv").write_text("1,0.0\n2,0.5\n")
    (run / "eval-best.json").write_text(json.dumps({"success_N0": 0.5}))
    (run / "starts.jsonl").write_text(json.dumps({"start": "new", "cycle": 0, "cpu": "x"}) + "\n")
    (run / "checkpoint.pt").write_bytes(b"x" * 1000)
    (tmp_path / "runs" / "not_a_run").mkdir()
    (tmp_path / "runs" / "not_a_run" / "config.json").write_text("{}")   # no log/: skipped
    return tmp_path


def test_copies_logs_configs_and_evals_not_checkpoints(runs, recipe):
    archive = recipe("archive_runs")
    copied = archive.archive(runs / "runs" / "benchmark", runs / "results", runs / "runs")
    got = {p.relative_to(runs / "results").as_posix() for p in copied}
    base = "benchmark/FetchMovingObstacle/bbox_hgg/seed0"
    assert got == {f"{base}/config.json", f"{base}/starts.jsonl", f"{base}/eval-best.json",
                   f"{base}/log/scalars/test/success.csv"}
    assert not (runs / "results" / base / "checkpoint.pt").exists()
    assert (runs / "results" / base / "log/scalars/test/success.csv").read_text() == "1,0.0\n2,0.5\n"


def test_archived_runs_are_found_by_the_plot_recipe(runs, recipe):
    archive, plot = recipe("archive_runs"), recipe("plot")
    archive.archive(runs / "runs", runs / "results", runs / "runs")
    found = plot.find_runs([runs / "results"])
    assert [p.relative_to(runs / "results").as_posix() for p in found] == ["benchmark/FetchMovingObstacle/bbox_hgg/seed0"]
    steps, values = plot.read_metric(found[0], "test/success")
    assert steps.tolist() == [1, 2] and values.tolist() == [0.0, 0.5]


def test_rerun_overwrites_a_grown_log(runs, recipe):
    archive = recipe("archive_runs")
    src = runs / "runs"
    archive.archive(src, runs / "results", src)
    (src / "benchmark/FetchMovingObstacle/bbox_hgg/seed0/log/scalars/test/success.csv").write_text("1,0.0\n2,0.5\n3,0.9\n")
    archive.archive(src, runs / "results", src)
    assert (runs / "results/benchmark/FetchMovingObstacle/bbox_hgg/seed0/log/scalars/test/success.csv").read_text().endswith("3,0.9\n")


def test_a_source_outside_the_root_is_refused(runs, recipe):
    archive = recipe("archive_runs")
    with pytest.raises(ValueError, match="not below"):
        archive.archive(runs / "runs", runs / "results", runs / "elsewhere")


def test_plot_colours_stay_distinct_past_the_default_cycle(recipe):
    """A task with a dozen ablations: every label its own colour (matplotlib's default cycle repeats after 10)."""
    plot = recipe("plot")
    labels = [f"ablation_{i}" for i in range(12)]
    colour = plot.colours(reversed(labels))
    assert set(colour) == set(labels) and len(set(colour.values())) == 12
    assert plot.colours(labels[:3]) == plot.colours(labels[2::-1])   # by name, not by the order given


def _exploration(root, folder, seed, **method):
    run = root / "runs" / "FetchSlideObstacle" / folder / f"seed{seed}"
    (run / "log" / "scalars" / "train").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps({"task": {"name": "FetchSlideObstacle"}, "seed": seed,
                                                 "method": {"name": "bbox_hgg", **method},
                                                 "run_dir": f"runs/FetchSlideObstacle/{folder}/seed{seed}"}))
    (run / "log" / "scalars" / "train" / "success.csv").write_text("1,0.0\n2,0.1\n")
    return run


def test_explorations_are_named_by_method_and_config_digest_with_an_index(tmp_path, recipe):
    """No free-form folder names: an exploration goes to <task>/<method>-<digest>/seed<k>; runs of one config
    share the folder; a folder of the same config and seeds run with other code gets ".2"; INDEX.md says what
    each config changes."""
    archive = recipe("archive_runs")
    for seed in (0, 1):
        _exploration(tmp_path, "bbox_hgg_eta-4_whatever", seed, eta=-4.0)
    _exploration(tmp_path, "bbox_hgg_eta-4_previous_encoder", 0, eta=-4.0)
    _exploration(tmp_path, "bbox_hgg_eta-3", 0, eta=-3.0)
    out = tmp_path / "results"
    archive.archive(tmp_path / "runs", out, tmp_path / "runs")
    groups = sorted(p.relative_to(out / "explorations").as_posix() for p in (out / "explorations").glob("*/*"))
    assert len(groups) == 3 and all(g.startswith("FetchSlideObstacle/bbox_hgg-") for g in groups)
    eta2 = [g for g in groups if sorted(x.name for x in (out / "explorations" / g).iterdir()) == ["seed0", "seed1"]]
    assert len(eta2) == 1
    twins = [g for g in groups if g.split(".")[0] == eta2[0].split(".")[0]]     # the same digest, ".2" on one
    assert len(twins) == 2 and sum(g.endswith(".2") for g in twins) == 1
    archive.archive(tmp_path / "runs", out, tmp_path / "runs")             # again: the same folders
    assert sorted(p.relative_to(out / "explorations").as_posix() for p in (out / "explorations").glob("*/*")) == groups
    index = archive.index(out / "explorations")
    assert "`method.eta=-3.0`" in index and index.count("`method.eta=-4.0`") == 2
    assert "`runs/FetchSlideObstacle/bbox_hgg_eta-3`" in index


def test_an_ab_run_keeps_its_arm_path_and_benchmark_ab_reads_the_copy(tmp_path, recipe):
    archive, bench = recipe("archive_runs"), recipe("benchmark")
    for arm in ("ddpg", "td3"):
        run = tmp_path / "runs" / "ab" / "FetchMovingObstacle" / arm / "seed101"
        (run / "log" / "scalars" / "test").mkdir(parents=True)
        (run / "config.json").write_text(json.dumps({"task": {"name": "FetchMovingObstacle"},
                                                     "method": {"name": "bbox_hgg"}, "seed": 101,
                                                     "run_dir": f"runs/ab/FetchMovingObstacle/{arm}/seed101"}))
        (run / "log" / "scalars" / "test" / "success.csv").write_text("2,0.5\n4,0.9\n")
    archive.archive(tmp_path / "runs" / "ab", tmp_path / "results", tmp_path / "runs")
    folder = tmp_path / "results" / "ab" / "FetchMovingObstacle"
    assert sorted(p.name for p in folder.iterdir()) == ["ddpg", "td3"]
    assert not (tmp_path / "results" / "explorations").exists()
    out = bench.ab(folder)
    assert {arm: s["seeds"] for arm, s in out["arms"].items()} == {"ddpg": 1, "td3": 1}
    second = tmp_path / "runs" / "ab2" / "FetchMovingObstacle" / "ddpg_starved_uniform" / "seed111"
    (second / "log" / "scalars").mkdir(parents=True)
    (second / "config.json").write_text(json.dumps({"task": {"name": "FetchMovingObstacle"}, "seed": 111,
                                                    "method": {"name": "bbox_hgg"}}))
    assert archive.target_of(second, tmp_path / "runs").as_posix() == "ab2/FetchMovingObstacle/ddpg_starved_uniform/seed111"
    check = tmp_path / "runs" / "precision" / "FetchMovingObstacle" / "ddpg_bf16" / "seed141"   # a declared check's run
    (check / "log" / "scalars").mkdir(parents=True)
    (check / "config.json").write_text(json.dumps({"task": {"name": "FetchMovingObstacle"}, "seed": 141,
                                                   "method": {"name": "bbox_hgg"}}))
    assert archive.target_of(check, tmp_path / "runs").as_posix() == "precision/FetchMovingObstacle/ddpg_bf16/seed141"
    other = tmp_path / "runs" / "precisions" / "FetchMovingObstacle" / "x" / "seed1"   # any other folder: exploration
    (other / "log" / "scalars").mkdir(parents=True)
    (other / "config.json").write_text(json.dumps({"task": {"name": "FetchMovingObstacle"}, "seed": 1,
                                                   "method": {"name": "bbox_hgg"}}))
    assert archive.target_of(other, tmp_path / "runs").parts[0] == "explorations"
