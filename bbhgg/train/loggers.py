"""Experiment loggers: TorchRL's CSV logger, teed to TensorBoard, Weights & Biases or MLflow on request.

``make_logger(kind, run_dir)`` picks the backend of ``logger=csv|tensorboard|wandb|mlflow`` (the training recipe's
``logger`` field). Whatever the kind, the scalars are written by TorchRL's :class:`~torchrl.record.loggers.CSVLogger`
to ``<run_dir>/<exp_name>/scalars/<name>.csv``: those files are the run folder's record, which resume, the
summaries (:mod:`bbhgg.train.run_logs`, ``recipes/summarize_runs.py``) and the plots read. With another kind,
:class:`TeeLogger` forwards every call to the CSV logger *and* to the chosen TorchRL logger, whose files also stay
inside the run folder and which needs no network:

* ``csv`` (the default): :class:`~torchrl.record.loggers.CSVLogger` only; no extra.
* ``tensorboard``: :class:`~torchrl.record.loggers.TensorboardLogger`, event files in
  ``<run_dir>/tensorboard/<exp_name>/`` (``tensorboard --logdir <run_dir>/tensorboard``); extra ``tensorboard``.
* ``wandb``: :class:`~torchrl.record.loggers.WandbLogger`, offline, in ``<run_dir>/wandb/offline-run-*``
  (``wandb sync`` uploads it later; ``WANDB_MODE=online`` in the environment logs online instead); extra ``wandb``.
* ``mlflow``: :class:`~torchrl.record.loggers.MLFlowLogger` with a SQLite store ``<run_dir>/mlflow/mlflow.db``
  (MLflow >= 3.10 takes no plain-file store) and artifacts in ``<run_dir>/mlflow/artifacts``
  (``mlflow ui --backend-store-uri sqlite:///<run_dir>/mlflow/mlflow.db``); extra ``mlflow``.

The extras install with ``pip install "bbhgg[tensorboard]"`` (or ``wandb``, ``mlflow``).

A resumed run continues the same CSV files; the other
backends start a new run (TensorBoard: a new event file in the same folder) and may show the cycles repeated after
the last checkpoint once.

Examples:
    >>> import tempfile, pathlib
    >>> from bbhgg.train.loggers import make_logger
    >>> run_dir = pathlib.Path(tempfile.mkdtemp())
    >>> logger = make_logger("csv", run_dir)
    >>> logger.log_scalar("test/success", 0.5, step=1)
    >>> (run_dir / "log" / "scalars" / "test" / "success.csv").read_text()
    '1,0.5\\n'
"""
from __future__ import annotations

import importlib.util
import os
from collections.abc import Sequence
from pathlib import Path

from torchrl.record.loggers import CSVLogger, Logger

__all__ = ["LOGGERS", "EXTRAS", "make_logger", "TeeLogger"]

#: The kinds ``make_logger`` builds.
LOGGERS = ("csv", "tensorboard", "wandb", "mlflow")
#: Per kind, the module it needs and the package extra that installs it.
EXTRAS = {"tensorboard": ("tensorboard", "tensorboard"), "wandb": ("wandb", "wandb"), "mlflow": ("mlflow", "mlflow")}


class TeeLogger(Logger):
    """A TorchRL logger that forwards every call to several loggers (the CSV record first).

    Args:
        loggers: the TorchRL loggers, in the order they are called.

    Examples:
        >>> import tempfile
        >>> from torchrl.record.loggers import CSVLogger
        >>> a, b = CSVLogger("a", tempfile.mkdtemp()), CSVLogger("b", tempfile.mkdtemp())
        >>> tee = TeeLogger([a, b])
        >>> tee.log_scalar("x", 1.0, step=0)
        >>> a.experiment.scalars["x"], b.experiment.scalars["x"]
        ([(0, 1.0)], [(0, 1.0)])
    """

    def __init__(self, loggers: Sequence[Logger]) -> None:
        if not loggers:
            raise ValueError("TeeLogger needs at least one logger")
        self.loggers = list(loggers)
        super().__init__(exp_name=self.loggers[0].exp_name, log_dir=self.loggers[0].log_dir)

    def _create_experiment(self):
        return [logger.experiment for logger in self.loggers]

    def log_scalar(self, name: str, value: float, step: int | None = None) -> None:
        for logger in self.loggers:
            logger.log_scalar(name, value, step=step)

    def log_video(self, name: str, video, step: int | None = None, **kwargs) -> None:
        for logger in self.loggers:
            logger.log_video(name, video, step=step, **kwargs)

    def log_hparams(self, cfg) -> None:
        for logger in self.loggers:
            logger.log_hparams(cfg)

    def log_histogram(self, name: str, data, **kwargs) -> None:
        for logger in self.loggers:
            logger.log_histogram(name, data, **kwargs)

    def flush(self, timeout: float | None = None) -> None:
        for logger in self.loggers:
            logger.flush()

    def shutdown(self, timeout: float | None = None) -> None:
        if self._service_shutdown:
            return
        for logger in self.loggers:
            logger.shutdown()
        self._service_shutdown = True

    def __repr__(self) -> str:
        return f"TeeLogger({', '.join(type(logger).__name__ for logger in self.loggers)})"


def _backend(kind: str, run_dir: Path, exp_name: str) -> Logger:
    module, extra = EXTRAS[kind]
    if importlib.util.find_spec(module) is None:
        raise ImportError(f"logger={kind} needs the {module} package: pip install 'bbhgg[{extra}]'")
    if kind == "tensorboard":
        from torchrl.record.loggers import TensorboardLogger

        return TensorboardLogger(exp_name=exp_name, log_dir=str(run_dir / "tensorboard"))
    if kind == "wandb":
        from torchrl.record.loggers import WandbLogger

        os.environ.setdefault("WANDB_SILENT", "true")
        (run_dir / "wandb").mkdir(parents=True, exist_ok=True)
        # offline=False: TorchRL's offline flag sets WANDB_MODE for the whole process; mode= is per run
        return WandbLogger(exp_name=run_dir.name, save_dir=str(run_dir), project="bbhgg",
                           mode=os.environ.get("WANDB_MODE", "offline"), log_env_packages=False)
    from torchrl.record.loggers import MLFlowLogger

    store = run_dir / "mlflow"
    store.mkdir(parents=True, exist_ok=True)
    return MLFlowLogger(exp_name=run_dir.name, tracking_uri=f"sqlite:///{store.resolve() / 'mlflow.db'}",
                        artifact_location=(store / "artifacts").resolve().as_uri())


def make_logger(kind: str, run_dir: str | os.PathLike, exp_name: str = "log") -> Logger:
    """The logger of ``logger=<kind>``: TorchRL's CSV logger, teed to the chosen backend unless ``kind="csv"``.

    Args:
        kind: one of :data:`LOGGERS`.
        run_dir: the run folder; every backend writes inside it.
        exp_name: the CSV logger's folder name under ``run_dir`` (and TensorBoard's). Defaults to ``"log"``
            (``<run_dir>/log/scalars/*.csv``). W&B and MLflow name their run after the run folder.

    Returns:
        a :class:`~torchrl.record.loggers.CSVLogger` for ``"csv"``, else a :class:`TeeLogger` of the CSV logger and
        the backend's TorchRL logger.

    Raises:
        ValueError: an unknown kind.
        ImportError: the backend's package is not installed (the message names the extra).
    """
    if kind not in LOGGERS:
        raise ValueError(f"unknown logger {kind!r}; expected one of {', '.join(LOGGERS)}")
    run_dir = Path(run_dir)
    csv = CSVLogger(exp_name=exp_name, log_dir=str(run_dir))
    if kind == "csv":
        return csv
    return TeeLogger([csv, _backend(kind, run_dir, exp_name)])
