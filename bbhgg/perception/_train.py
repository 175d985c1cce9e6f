"""What the two perception recipes (``train_monet.py``, ``train_bbox_encoder.py``) share: a resumable training
state and one optimiser step with the cosine learning rate, gradient clip and non-finite-loss skip."""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import torch

from bbhgg.perception._io import load_weights, save_atomic

__all__ = ["ResumableTraining", "cosine_lr", "optimiser_step"]


@dataclass
class ResumableTraining:
    """A perception run's model, optimiser, batch generator and counters, checkpointed and resumed as one.

    A checkpoint is refused (``SystemExit`` with the reason) when it is unreadable or was written by another
    config (its ``fingerprint`` differs), so a folder is never trained on with two configs.

    Args:
        what (str): the model's name in messages (``"MONet"``, ``"BboxEncoder"``).
        model (torch.nn.Module): the model trained.
        optimizer (torch.optim.Optimizer): its optimiser.
        generator (torch.Generator): the generator that draws the batches.
        fingerprint (dict): the config fields a resumed run must agree on.
        counters (dict): run counters (``step``, ``wall_clock``, ...), restored on resume.

    Examples:
        >>> import tempfile, torch
        >>> net = torch.nn.Linear(2, 1)
        >>> run = ResumableTraining("MONet", net, torch.optim.Adam(net.parameters()), torch.Generator(),
        ...                         {"lr": 1e-3}, {"step": 7})
        >>> path = Path(tempfile.mkdtemp()) / "checkpoint.pt"
        >>> _ = run.save(path)
        >>> again = ResumableTraining("MONet", net, torch.optim.Adam(net.parameters()), torch.Generator(),
        ...                           {"lr": 1e-3}, {"step": 0})
        >>> again.resume(path), again.counters["step"]
        (True, 7)
    """

    what: str
    model: torch.nn.Module
    optimizer: torch.optim.Optimizer
    generator: torch.Generator
    fingerprint: dict
    counters: dict = field(default_factory=dict)

    def save(self, path: str | Path) -> Path:
        """Write the checkpoint atomically (model, optimiser, torch and batch RNG, counters, fingerprint)."""
        return save_atomic({"fingerprint": self.fingerprint, "model": self.model.state_dict(),
                            "optimizer": self.optimizer.state_dict(), "rng": torch.get_rng_state(),
                            "gen": self.generator.get_state(), "counters": dict(self.counters)}, path)

    def resume(self, path: str | Path) -> bool:
        """Restore from ``path`` if it exists; returns whether it did.

        Raises:
            SystemExit: the file is unreadable, or a checkpoint of another config.
        """
        path = Path(path)
        if not path.exists():
            return False
        try:
            state = load_weights(path, self.what)
        except ValueError as e:
            raise SystemExit(f"cannot resume: {e}; delete it or pass resume=false") from None
        if state["fingerprint"] != self.fingerprint:
            raise SystemExit(f"{path} is a checkpoint of another config; use another out= or resume=false.\n"
                             f"checkpoint: {state['fingerprint']}\nthis run:   {self.fingerprint}")
        self.model.load_state_dict(state["model"])
        self.optimizer.load_state_dict(state["optimizer"])
        torch.set_rng_state(state["rng"])
        self.generator.set_state(state["gen"])
        self.counters.update(state["counters"])
        return True


def cosine_lr(step: int, steps: int, lr: float, lr_final: float) -> float:
    """Cosine decay from ``lr`` at step 0 to ``lr * lr_final`` at ``steps``.

    Examples:
        >>> cosine_lr(0, 10, 1e-3, 0.1), cosine_lr(10, 10, 1e-3, 0.1)
        (0.001, 0.0001)
    """
    return lr * (lr_final + (1 - lr_final) * 0.5 * (1 + math.cos(math.pi * step / steps)))


def optimiser_step(loss: torch.Tensor, model: torch.nn.Module, optimizer: torch.optim.Optimizer, lr: float,
                   grad_clip: float | None, counters: dict, max_skipped: int = 100) -> torch.Tensor | None:
    """One Adam step on ``loss`` at learning rate ``lr``, the gradient norm clipped to ``grad_clip`` (none if falsy).

    A non-finite loss is skipped and counted in ``counters["skipped"]``.

    Returns:
        the gradient norm before clipping, or None for a skipped step.

    Raises:
        SystemExit: more than ``max_skipped`` non-finite losses in the run.
    """
    for group in optimizer.param_groups:
        group["lr"] = lr
    optimizer.zero_grad(set_to_none=True)
    if not torch.isfinite(loss):
        counters["skipped"] = counters.get("skipped", 0) + 1
        if counters["skipped"] > max_skipped:
            raise SystemExit(f"more than {max_skipped} non-finite losses; lower lr")
        return None
    loss.backward()
    grad_norm = torch.nn.utils.clip_grad_norm_(model.parameters(), grad_clip if grad_clip else float("inf"))
    optimizer.step()
    return grad_norm
