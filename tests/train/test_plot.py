"""plot.py's curve aggregation: seeds of different lengths, and the figure's summary numbers."""
import json

import numpy as np
import pytest


def test_aggregate_goes_on_past_the_shortest_seed(recipe):
    plot = recipe("plot")
    short = (np.array([2, 4]), np.array([0.0, 1.0]))
    long = (np.array([2, 4, 6, 8]), np.array([1.0, 0.5, 0.8, 0.2]))
    odd = (np.array([3]), np.array([0.4]))                       # a step no other seed logged
    a = plot.aggregate([short, long, odd])
    assert a["steps"].tolist() == [2, 3, 4, 6, 8]
    assert a["seeds_per_step"].tolist() == [2, 1, 2, 1, 1]
    assert a["median"].tolist() == pytest.approx([0.5, 0.4, 0.75, 0.8, 0.2])
    assert a["q25"].tolist() == pytest.approx([0.25, 0.4, 0.625, 0.8, 0.2])
    assert a["q75"].tolist() == pytest.approx([0.75, 0.4, 0.875, 0.8, 0.2])


def test_aggregate_of_equal_seeds_is_the_plain_median(recipe):
    plot = recipe("plot")
    rng = np.random.default_rng(0)
    steps = np.arange(1, 11)
    ys = rng.random((5, 10))
    a = plot.aggregate([(steps, y) for y in ys])
    assert np.allclose(a["median"], np.median(ys, 0)) and np.allclose(a["q25"], np.percentile(ys, 25, 0))
    assert (a["seeds_per_step"] == 5).all()


def test_curves_figure_draws_the_longer_seed(tmp_path, recipe, monkeypatch):
    plot = recipe("plot")
    logs = {"a": {2: 0.1, 4: 0.3}, "b": {2: 0.2, 4: 0.4, 6: 0.9}}
    monkeypatch.setattr(plot, "read_scalar", lambda run, metric: logs[run.name])
    groups = {("T", "m"): [(tmp_path / "a", {"episodes": 50}), (tmp_path / "b", {"episodes": 50})]}
    summary = {}
    plot.curves_figure("T", "test/success", groups, summary, tmp_path / "c.png", primary=True)
    assert (tmp_path / "c.png").stat().st_size > 1000
    m = json.loads(json.dumps(summary))["T"]["m"]
    assert m["episodes"] == [100, 200, 300] and m["seeds"] == 2 and m["seeds_per_step"] == [2, 2, 1]
    assert m["median"] == pytest.approx([0.15, 0.35, 0.9])
