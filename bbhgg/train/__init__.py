"""Training plumbing shared by the recipes: configs, the DDPG update, evaluation, checkpoints."""
from bbhgg.train.async_eval import AsyncTester
from bbhgg.train.checkpoint import CheckpointError, load_checkpoint, save_checkpoint
from bbhgg.train.config import ExperimentConfig, MethodConfig, TaskConfig, parse_config
from bbhgg.train.evaluate import evaluate

__all__ = ["ExperimentConfig", "MethodConfig", "TaskConfig", "parse_config", "evaluate", "save_checkpoint",
           "load_checkpoint", "CheckpointError", "AsyncTester"]
