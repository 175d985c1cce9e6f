"""Object index inference (paper Algorithm 1, SPEC §6) and obstacle regions from encoder boxes (eq. 11-12).

Index inference tells which of the BboxEncoder's K slots is the puck and which are obstacles, from two sets of
rollouts through the encoder:

* A: no action (the puck stays where it is; only the obstacles move);
* B: uniform random actions in ``[-1, 1]^4`` (the invisible gripper pushes the puck around).

Present slots are those with mean presence over A above ``threshold`` (0.8, SPEC §6; the authors' code used 0.7);
the puck is the present slot whose mean position shifts most between A and B
(``d_i = ||mean_A pos_i - mean_B pos_i||_2``), the obstacles are the other present slots in ascending order.

Both phases run with the **same env seed**, so the obstacles draw the same speeds and directions and follow the
same trajectories in A and B: only the agent's actions differ, which is the premise of Algorithm 1. (The
authors' rollouts drew fresh obstacle motions in each phase, which is what made a slow obstacle able to win
against a puck the random actions rarely touched; reference note §6.5.)

:func:`encoder_obstacle_regions` turns the obstacle slots' boxes over random-action rollouts, mapped to table
metres through the task camera, into the region each obstacle always occupies (``bbhgg.graph``'s
:func:`~bbhgg.graph.always_occupied_regions`), which feeds HGG's distance graph.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
import torch

__all__ = ["IndexResult", "infer_indices", "slot_rollouts", "index_inference", "encoder_obstacle_regions"]


@dataclass
class IndexResult:
    """Algorithm 1's result.

    Attributes:
        object_slot: the puck's slot.
        obstacle_slots: the obstacles' slots, ascending.
        active_slots: all present slots, ascending.
        mean_presence: ``[K]`` mean presence over the no-action rollouts.
        shift: ``[K]`` ``||mean_A pos - mean_B pos||_2`` per slot (normalised image units).
        threshold: the presence threshold used.
    """

    object_slot: int
    obstacle_slots: list[int]
    active_slots: list[int]
    mean_presence: list[float]
    shift: list[float]
    threshold: float

    def to_dict(self) -> dict:
        return asdict(self)


def infer_indices(no_action_pos, no_action_presence, random_pos, threshold: float = 0.8) -> IndexResult:
    """Algorithm 1 on slot trajectories (any leading dims are pooled: episodes x frames).

    Args:
        no_action_pos: ``[..., K, 2]`` slot centres over the no-action rollouts (set A^p).
        no_action_presence: ``[..., K]`` presence over the no-action rollouts (A^pres).
        random_pos: ``[..., K, 2]`` slot centres over the random-action rollouts (B^p).
        threshold: presence threshold delta. Defaults to 0.8.

    Raises:
        ValueError: shapes that do not fit, or no slot present.

    Examples:
        >>> rng = np.random.default_rng(0)
        >>> a = np.zeros((100, 3, 2)); a[:, 0, 0] = np.linspace(-0.5, 0.5, 100)   # slot 0: a moving bar
        >>> b = a.copy(); b[:, 2] += [0.3, 0.1]                                     # slot 2: pushed in B
        >>> pres = np.tile([0.99, 0.05, 0.97], (100, 1))                            # slot 1: empty
        >>> r = infer_indices(a, pres, b)
        >>> r.object_slot, r.obstacle_slots, r.active_slots
        (2, [0], [0, 2])
    """
    a = np.asarray(no_action_pos, dtype=np.float64)
    p = np.asarray(no_action_presence, dtype=np.float64)
    b = np.asarray(random_pos, dtype=np.float64)
    if a.ndim < 2 or a.shape[-1] != 2 or p.shape != a.shape[:-1] or b.ndim < 2 or b.shape[-2:] != a.shape[-2:]:
        raise ValueError(f"expected A^p [..., K, 2], A^pres [..., K], B^p [..., K, 2]; got {a.shape}, {p.shape}, "
                         f"{b.shape}")
    k = a.shape[-2]
    mu_pres = p.reshape(-1, k).mean(0)
    active = [int(i) for i in np.flatnonzero(mu_pres > threshold)]
    if not active:
        raise ValueError(f"no slot is present (mean presence {np.round(mu_pres, 3).tolist()} <= {threshold}); "
                         "is the encoder trained, and are the images those of the task?")
    shift = np.linalg.norm(a.reshape(-1, k, 2).mean(0) - b.reshape(-1, k, 2).mean(0), axis=-1)
    m = max(active, key=lambda i: shift[i])
    return IndexResult(object_slot=m, obstacle_slots=[i for i in active if i != m], active_slots=active,
                       mean_presence=mu_pres.tolist(), shift=shift.tolist(), threshold=float(threshold))


def slot_rollouts(task: str, encoder, *, episodes: int = 10, steps: int = 50, random_actions: bool, seed: int = 0,
                  keys: tuple[str, ...] = (), nthread: int | None = 1) -> dict[str, torch.Tensor]:
    """Roll out ``episodes`` envs (batched) for ``steps`` steps through the encoder; reset frame included.

    Args:
        task: task name.
        encoder: a :class:`~bbhgg.perception.BboxEncoder` or a checkpoint path.

    Keyword Args:
        episodes (int): batched envs, one episode each. Defaults to 10.
        steps (int): steps per episode (``steps + 1`` frames). Defaults to 50.
        random_actions (bool): uniform random actions, else zeros.
        seed (int): env seed. Defaults to 0.
        keys (tuple of str): env keys to return besides the slots (e.g. the simulator's boxes, for evaluation).
        nthread (int, optional): physics threads of the batched env (None: one per core). Defaults to 1.

    Returns:
        ``{"slot_boxes": [E, T+1, K, 4], "slot_presence": [E, T+1, K], **keys}``.
    """
    from torchrl.envs import TransformedEnv

    from bbhgg.envs import make_env
    from bbhgg.transforms.perception import BboxEncoderTransform

    base = make_env(task, episodes, from_pixels=True, seed=seed, nthread=nthread)
    env = TransformedEnv(base, BboxEncoderTransform(encoder))
    gen = torch.Generator().manual_seed(seed + 1)

    def policy(td):
        shape = (*td.batch_size, 4)
        td["action"] = torch.rand(shape, generator=gen) * 2 - 1 if random_actions else torch.zeros(shape)
        return td

    try:
        with torch.no_grad():
            td = env.rollout(steps, policy, break_when_any_done=False)
    finally:
        env.close()
    out = {}
    for k in ("slot_boxes", "slot_presence", *keys):
        out[k] = torch.cat([td[k][:, :1], td["next", k]], dim=1)
    return out


def index_inference(task: str, encoder, *, episodes: int = 10, steps: int = 50, threshold: float = 0.8,
                    seed: int = 0) -> IndexResult:
    """Algorithm 1 for a task: no-action and random-action rollouts (same env seed) through the encoder.

    Args:
        task: task name.
        encoder: a :class:`~bbhgg.perception.BboxEncoder` or a checkpoint path.

    Keyword Args:
        episodes (int): episodes per phase (batched envs). Defaults to 10 (the authors).
        steps (int): steps per episode. Defaults to 50 (the authors: 51 frames per episode).
        threshold (float): presence threshold. Defaults to 0.8.
        seed (int): env seed of both phases. Defaults to 0.
    """
    from bbhgg.perception.bbox_encoder import BboxEncoder, load_bbox_encoder

    if not isinstance(encoder, BboxEncoder):
        encoder = load_bbox_encoder(encoder)
    a = slot_rollouts(task, encoder, episodes=episodes, steps=steps, random_actions=False, seed=seed)
    b = slot_rollouts(task, encoder, episodes=episodes, steps=steps, random_actions=True, seed=seed)
    return infer_indices(a["slot_boxes"][..., :2], a["slot_presence"], b["slot_boxes"][..., :2], threshold)


def encoder_obstacle_regions(task: str, encoder, index: IndexResult | dict | str | Path, *, episodes: int = 5,
                             steps: int = 50, seed: int = 0, plane_z: float | None = None):
    """Eq. 11-12 from the encoder: per obstacle slot, the region it always occupies over random-action rollouts.

    The obstacle slots' boxes are mapped to table metres through the task camera (as :class:`~bbhgg.transforms.
    SlotsToBoxes` does) and reduced by :func:`bbhgg.graph.always_occupied_regions`; the result plugs into
    ``GridDistance(centre, half, regions.boxes, present=regions.present)``.

    Args:
        task: task name.
        encoder: a :class:`~bbhgg.perception.BboxEncoder` or a checkpoint path.
        index: an :class:`IndexResult`, its dict, or the JSON file ``recipes/index_inference.py`` wrote.

    Keyword Args:
        episodes (int): random-action episodes (batched). Defaults to 5 (the authors' estimator).
        steps (int): steps per episode. Defaults to 50.
        seed (int): env seed. Defaults to 0.
        plane_z (float, optional): mapping plane height; defaults to the camera's (the table top).

    Returns:
        :class:`bbhgg.graph.ObstacleRegions` in metres (torch float32), one row per obstacle slot.
    """
    import json

    from bbhgg.envs import make_env
    from bbhgg.graph import always_occupied_regions

    if isinstance(index, (str, Path)):
        index = json.loads(Path(index).read_text())
    if isinstance(index, IndexResult):
        index = index.to_dict()
    obstacle_slots = list(index["obstacle_slots"])
    roll = slot_rollouts(task, encoder, episodes=episodes, steps=steps, random_actions=True, seed=seed)
    probe = make_env(task, 1)
    camera = probe.camera
    probe.close()
    metres = camera.normalized_box_to_world(roll["slot_boxes"][..., obstacle_slots, :], plane_z)  # [E, T+1, k, 4]
    return always_occupied_regions(metres)
