"""``logger=csv|tensorboard|wandb|mlflow``: every backend writes what was logged inside the run folder, offline,
and the CSV record under ``<run_dir>/log/scalars/`` is the same whatever the backend."""
from __future__ import annotations

import json
import os
import struct
import subprocess
import sys
from pathlib import Path

import pytest

from bbhgg.train import parse_config
from bbhgg.train.loggers import LOGGERS, TeeLogger, make_logger
from bbhgg.train.run_logs import read_scalar

ROOT = Path(__file__).resolve().parents[2]
VALUES = [(0, 0.25), (1, 0.5), (2, 0.75)]


def log_some(kind, run_dir):
    logger = make_logger(kind, run_dir)
    for step, value in VALUES:
        logger.log_scalar("test/success", value, step=step)
        logger.log_scalar("train/loss", -value, step=step)
    logger.shutdown()
    return logger


def csv_files(run_dir):
    base = Path(run_dir) / "log" / "scalars"
    return {str(p.relative_to(base)): p.read_text() for p in sorted(base.rglob("*.csv"))}


def test_csv_is_torchrls_csv_logger_as_before(tmp_path):
    from torchrl.record.loggers import CSVLogger

    logger = log_some("csv", tmp_path / "a")
    assert type(logger) is CSVLogger
    direct = CSVLogger(exp_name="log", log_dir=str(tmp_path / "b"))          # what recipes/train.py did before
    for step, value in VALUES:
        direct.log_scalar("test/success", value, step=step)
        direct.log_scalar("train/loss", -value, step=step)
    assert csv_files(tmp_path / "a") == csv_files(tmp_path / "b")
    assert csv_files(tmp_path / "a")["test/success.csv"] == "0,0.25\n1,0.5\n2,0.75\n"


def test_unknown_kind_and_config_validation(tmp_path):
    with pytest.raises(ValueError, match="unknown logger 'neptune'"):
        make_logger("neptune", tmp_path)
    with pytest.raises(ValueError, match="unknown logger 'tb'"):
        parse_config({"logger": "tb"})
    cfg = parse_config({"logger": "tensorboard"})
    assert cfg.logger == "tensorboard"
    assert cfg.fingerprint() == parse_config({}).fingerprint()          # a resume may switch the logger
    assert set(LOGGERS) == {"csv", "tensorboard", "wandb", "mlflow"}


def test_tee_forwards_every_call(tmp_path):
    class Recorder(TeeLogger):                    # a stand-in backend: a TeeLogger of one CSV logger
        pass

    from torchrl.record.loggers import CSVLogger

    a, b = CSVLogger("log", str(tmp_path / "a")), CSVLogger("log", str(tmp_path / "b"))
    tee = TeeLogger([a, Recorder([b])])
    tee.log_scalar("x", 2.0, step=3)
    tee.shutdown()
    assert a.experiment.scalars["x"] == b.experiment.scalars["x"] == [(3, 2.0)]
    assert not tee.is_alive and not a.is_alive and not b.is_alive
    with pytest.raises(ValueError):
        TeeLogger([])


def test_tensorboard_event_file_reads_back(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logger = log_some("tensorboard", tmp_path)
    assert isinstance(logger, TeeLogger)
    (events,) = (tmp_path / "tensorboard" / "log").glob("events.out.tfevents.*")
    acc = EventAccumulator(str(events.parent))
    acc.Reload()
    assert {"test/success", "train/loss"} <= set(acc.Tags()["scalars"])
    assert [(e.step, e.value) for e in acc.Scalars("test/success")] == VALUES
    assert csv_files(tmp_path)["test/success.csv"] == "0,0.25\n1,0.5\n2,0.75\n"   # the CSV record too


def wandb_records(path):
    """The records of an offline W&B run file (the LevelDB log format: 32 KiB blocks of chunks behind a W&B
    header), parsed with wandb's own protobuf messages."""
    from wandb.proto import wandb_internal_pb2

    data = path.read_bytes()
    assert data[:4] == b":W&B"
    pos, block, buf = 7, 32768, b""
    while pos + 7 <= len(data):
        left = block - pos % block
        if left < 7:                                              # a block's trailer
            pos += left
            continue
        _crc, length, kind = struct.unpack("<IHB", data[pos:pos + 7])
        if kind == 0:                                             # zero padding to the block's end
            pos += left
            continue
        chunk, pos = data[pos + 7:pos + 7 + length], pos + 7 + length
        buf = chunk if kind in (1, 2) else buf + chunk            # full / first / middle / last
        if kind in (1, 4):
            record = wandb_internal_pb2.Record()
            record.ParseFromString(buf)
            yield record


def test_wandb_offline_run_holds_the_history(tmp_path, monkeypatch):
    pytest.importorskip("wandb")
    monkeypatch.delenv("WANDB_MODE", raising=False)
    monkeypatch.setenv("WANDB_API_KEY", "")                          # no credentials: it must not try to log in
    log_some("wandb", tmp_path)
    (run_file,) = (tmp_path / "wandb").glob("offline-run-*/run-*.wandb")
    rows = [{item.key or "/".join(item.nested_key): json.loads(item.value_json) for item in r.history.item}
            for r in wandb_records(run_file) if r.WhichOneof("record_type") == "history"]
    assert [(row["test/step"], row["test/success"]) for row in rows if "test/success" in row] == VALUES
    assert [row["train/loss"] for row in rows if "train/loss" in row] == [-v for _, v in VALUES]
    assert csv_files(tmp_path)["test/success.csv"] == "0,0.25\n1,0.5\n2,0.75\n"


@pytest.mark.slow
def test_mlflow_store_holds_the_metrics(tmp_path):
    pytest.importorskip("mlflow")
    from mlflow.tracking import MlflowClient

    log_some("mlflow", tmp_path)
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow' / 'mlflow.db'}")
    (experiment,) = [e for e in client.search_experiments() if e.name == tmp_path.name]
    (run,) = client.search_runs([experiment.experiment_id])
    assert [(m.step, m.value) for m in client.get_metric_history(run.info.run_id, "test/success")] == VALUES
    assert csv_files(tmp_path)["test/success.csv"] == "0,0.25\n1,0.5\n2,0.75\n"


@pytest.mark.slow
def test_train_recipe_with_tensorboard_keeps_the_csv_record(tmp_path):
    pytest.importorskip("tensorboard")
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    run_dir = tmp_path / "run"
    tiny = ["experiment=small", "task=FetchPush", "method=her", "cycles=2", "episodes=2", "updates_per_episode=1",
            "warmup_steps=50", "eval_episodes=2", "batch_size=16", "buffer_episodes=10", "hidden=16", "threads=1",
            "max_cycles=2", "save_replay=false", f"run_dir={run_dir}", "logger=tensorboard"]
    env = {**os.environ, "MUJOCO_GL": "egl", "PYTHONUNBUFFERED": "1"}
    p = subprocess.run([sys.executable, str(ROOT / "recipes" / "train.py"), *tiny], capture_output=True, text=True,
                       env=env, timeout=300)
    assert p.returncode == 0, p.stdout[-3000:] + p.stderr[-3000:]
    success = read_scalar(run_dir, "test/success")                     # the CSV record, as the tools read it
    assert sorted(success) == [1, 2]
    (events,) = (run_dir / "tensorboard" / "log").glob("events.out.tfevents.*")
    acc = EventAccumulator(str(events.parent))
    acc.Reload()
    board = {e.step: e.value for e in acc.Scalars("test/success")}
    assert board == pytest.approx(success, abs=1e-6)                   # float32 in the event file
    logged = {p.relative_to(run_dir / "log" / "scalars").with_suffix("").as_posix()
              for p in (run_dir / "log" / "scalars").rglob("*.csv")}
    assert len(logged) > 5 and set(acc.Tags()["scalars"]) == logged   # every scalar went to both
