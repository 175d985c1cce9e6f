"""Object index inference (paper Sec. V-C1, Algorithm 1) and obstacle regions from encoder boxes (eq. 11-12).

Index inference tells which of the BboxEncoder's K slots is the puck and which are obstacles, from two sets of
rollouts through the encoder:

* A: no action (the puck stays where it is; only the obstacles move);
* B: uniform random actions in ``[-1, 1]^4`` (the invisible gripper pushes the puck around).

Present slots are those with mean presence over A above ``threshold`` (0.8, Algorithm 1's delta; the authors' code used 0.7);
the puck is the present slot whose mean position shifts most between A and B
(``d_i = ||mean_A pos_i - mean_B pos_i||_2``), the obstacles are the other present slots in ascending order.

**Duplicate slots.** MONet at the size trained here sometimes gives one object two slots (the red puck, the halves
of a long bar), and the BboxEncoder follows it. :func:`group_slots` therefore groups present slots whose boxes
coincide (IoU >= 0.5) in at least 95 % of all frames of both phases: one group is one object (the halves of a
split bar do not coincide and stay apart). The puck is
the group of the largest-shift slot, the obstacles the other groups (ordered by their first slot), and
:class:`~bbhgg.transforms.SlotsToBoxes` writes the union box of each group. Without duplicates every group has one
slot and this is exactly Algorithm 1.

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

__all__ = ["IndexResult", "group_slots", "infer_indices", "slot_rollouts", "index_inference", "encoder_obstacle_regions"]


@dataclass
class IndexResult:
    """Algorithm 1's result.

    Attributes:
        object_slot: the puck's slot (the largest shift).
        obstacle_slots: the obstacles' slots, ascending (the first slot of each obstacle group).
        active_slots: all present slots, ascending.
        object_slots: all slots of the puck's group (``object_slot`` first).
        obstacle_groups: the slots of each obstacle, one list per obstacle.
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
    object_slots: list[int] | None = None
    obstacle_groups: list[list[int]] | None = None

    def __post_init__(self) -> None:
        if self.object_slots is None:
            self.object_slots = [self.object_slot]
        if self.obstacle_groups is None:
            self.obstacle_groups = [[s] for s in self.obstacle_slots]

    def to_dict(self) -> dict:
        return asdict(self)


def group_slots(boxes, slots: list[int], *, same_object_fraction: float = 0.95, min_iou: float = 0.5) -> list[list[int]]:
    """Group slots that show the same object: box IoU >= ``min_iou`` in >= ``same_object_fraction`` of the frames.

    Args:
        boxes: ``[..., K, 4]`` slot boxes ``(cx, cy, hx, hy)`` over frames (leading dims pooled).
        slots: the slots to group (the present ones).

    Keyword Args:
        same_object_fraction (float): how often two slots must coincide to be one object. Defaults to 0.95.
        min_iou (float): the IoU that counts as coinciding. Defaults to 0.5 (touching walls have IoU 0).

    Returns:
        Groups (connected components), each ascending, ordered by their first slot.

    Examples:
        >>> b = np.zeros((10, 3, 4)); b[..., 2:] = 0.1
        >>> b[:, 0, 0] = np.linspace(-0.5, 0.5, 10); b[:, 1, 0] = b[:, 0, 0] + 0.02; b[:, 2, 0] = b[:, 0, 0] + 0.2
        >>> group_slots(b, [0, 1, 2])      # slot 1 shows slot 0's object again; slot 2 only touches it
        [[0, 1], [2]]
    """
    from bbhgg.perception.metrics import box_iou

    b = np.asarray(boxes, dtype=np.float64)
    k = b.shape[-2]
    b = b.reshape(-1, k, 4)
    parent = {s: s for s in slots}

    def find(s):
        while parent[s] != s:
            s = parent[s]
        return s

    for i, si in enumerate(slots):
        for sj in slots[i + 1:]:
            if (box_iou(b[:, si], b[:, sj]) >= min_iou).mean() >= same_object_fraction:
                parent[find(sj)] = find(si)
    groups: dict[int, list[int]] = {}
    for s in slots:
        groups.setdefault(find(s), []).append(s)
    return sorted((sorted(g) for g in groups.values()), key=lambda g: g[0])


def infer_indices(no_action_pos, no_action_presence, random_pos, threshold: float = 0.8, *, boxes=None,
                  same_object_fraction: float = 0.95) -> IndexResult:
    """Algorithm 1 on slot trajectories (any leading dims are pooled: episodes x frames).

    Args:
        no_action_pos: ``[..., K, 2]`` slot centres over the no-action rollouts (set A^p).
        no_action_presence: ``[..., K]`` presence over the no-action rollouts (A^pres).
        random_pos: ``[..., K, 2]`` slot centres over the random-action rollouts (B^p).
        threshold: presence threshold delta. Defaults to 0.8.

    Keyword Args:
        boxes (array-like, optional): ``[..., K, 4]`` slot boxes over all frames of both phases; when given, present
            slots on one object are grouped (:func:`group_slots`). Defaults to None (no grouping: Algorithm 1).
        same_object_fraction (float): see :func:`group_slots`. Defaults to 0.95.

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
    groups = group_slots(boxes, active, same_object_fraction=same_object_fraction) if boxes is not None \
        else [[i] for i in active]
    obj = next(g for g in groups if m in g)
    obstacles = [g for g in groups if g is not obj]
    return IndexResult(object_slot=m, obstacle_slots=[g[0] for g in obstacles], active_slots=active,
                       mean_presence=mu_pres.tolist(), shift=shift.tolist(), threshold=float(threshold),
                       object_slots=[m] + [i for i in obj if i != m], obstacle_groups=obstacles)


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
                    seed: int = 0, group: bool = True) -> IndexResult:
    """Algorithm 1 for a task: no-action and random-action rollouts (same env seed) through the encoder.

    Args:
        task: task name.
        encoder: a :class:`~bbhgg.perception.BboxEncoder` or a checkpoint path.

    Keyword Args:
        episodes (int): episodes per phase (batched envs). Defaults to 10 (the authors).
        steps (int): steps per episode. Defaults to 50 (the authors: 51 frames per episode).
        threshold (float): presence threshold. Defaults to 0.8.
        seed (int): env seed of both phases. Defaults to 0.
        group (bool): group slots on one object (:func:`group_slots`). Defaults to True.
    """
    from bbhgg.perception.bbox_encoder import BboxEncoder, load_bbox_encoder

    if not isinstance(encoder, BboxEncoder):
        encoder = load_bbox_encoder(encoder)
    a = slot_rollouts(task, encoder, episodes=episodes, steps=steps, random_actions=False, seed=seed)
    b = slot_rollouts(task, encoder, episodes=episodes, steps=steps, random_actions=True, seed=seed)
    both = torch.cat([a["slot_boxes"], b["slot_boxes"]])
    return infer_indices(a["slot_boxes"][..., :2], a["slot_presence"], b["slot_boxes"][..., :2], threshold,
                         boxes=both if group else None)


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
    from bbhgg.transforms.perception import SlotsToBoxes

    roll = slot_rollouts(task, encoder, episodes=episodes, steps=steps, random_actions=True, seed=seed)
    probe = make_env(task, 1)
    camera = probe.camera
    probe.close()
    to_boxes = SlotsToBoxes(index.get("object_slots", index["object_slot"]),
                            index.get("obstacle_groups", index["obstacle_slots"]), camera, plane_z=plane_z)
    _, metres = to_boxes.to_metres(roll["slot_boxes"], roll["slot_presence"])                  # [E, T+1, k, 4]
    if metres.shape[-2] == 0:                                                                 # no obstacle
        from bbhgg.graph import ObstacleRegions

        return ObstacleRegions(metres.new_zeros(0, 4), torch.zeros(0, dtype=torch.bool))
    return always_occupied_regions(metres)
