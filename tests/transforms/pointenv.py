"""A small goal-conditioned TorchRL env that is not bbhgg's: a 2-D point pushes a puck past a moving obstacle box.

It knows nothing of bbhgg; it follows only the goal protocol of ``docs/transforms.md`` (``desired_goal`` in its state
spec, each step's reward and success against the step input's ``desired_goal``) and the optional reset input
``object_start``. Any batch shape; optional 64 x 64 top-view ``pixels`` for the perception transforms.
"""
from __future__ import annotations

import math

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from bbhgg.envs import TopDownCamera

PUCK_HALF, OBSTACLE_HALF = 0.03, (0.08, 0.03)
#: a camera over the table's centre that sees [-0.5, 0.5]^2 (the table of this env) in 64 x 64 pixels
CAMERA = TopDownCamera(pos=(0.0, 0.0, 1.0 / math.tan(math.radians(45.0) / 2) * 0.5), fovy=45.0, width=64, height=64,
                       plane_z=0.0)


class PointPusherEnv(EnvBase):
    """A point (``observation[:2]``) pushes a puck (``achieved_goal``) to ``desired_goal``; an obstacle slides along x.

    Keys: ``observation`` ``[4]`` (point, puck), ``achieved_goal`` / ``desired_goal`` ``[3]`` (z = 0),
    ``object_box`` ``[4]``, ``obstacle_boxes`` ``[1, 4]``, ``collision`` ``[1]``, ``is_success`` ``[1]``, optional
    ``pixels`` ``[64, 64, 3]``; ``action`` ``[2]``; ``reward`` -1 / 0; ``truncated`` after ``horizon`` steps.
    """

    batch_locked = True
    distance_threshold = 0.05
    control_dt = 0.04

    def __init__(self, batch_size=(), *, from_pixels: bool = False, horizon: int = 8, seed: int | None = None) -> None:
        super().__init__(batch_size=torch.Size(batch_size))
        self.from_pixels, self.horizon = bool(from_pixels), int(horizon)
        self.rng = torch.Generator()
        self._set_seed(0 if seed is None else seed)
        b = self.batch_size
        self._point, self._puck = torch.zeros(*b, 2), torch.zeros(*b, 2)
        self._goal, self._k = torch.zeros(*b, 3), torch.zeros(b, dtype=torch.long)
        obs = {"observation": Unbounded((*b, 4)), "achieved_goal": Unbounded((*b, 3)),
               "desired_goal": Unbounded((*b, 3)), "object_box": Unbounded((*b, 4)),
               "obstacle_boxes": Unbounded((*b, 1, 4)), "collision": Categorical(2, (*b, 1), dtype=torch.bool),
               "is_success": Categorical(2, (*b, 1), dtype=torch.bool)}
        if self.from_pixels:
            obs["pixels"] = Bounded(0, 255, (*b, 64, 64, 3), dtype=torch.uint8)
        self.observation_spec = Composite(obs, shape=b)
        self.state_spec = Composite(desired_goal=Unbounded((*b, 3)), shape=b)   # it takes goals
        self.action_spec = Bounded(-1.0, 1.0, (*b, 2))
        self.reward_spec = Unbounded((*b, 1))
        flag = lambda: Categorical(2, (*b, 1), dtype=torch.bool)  # noqa: E731
        self.done_spec = Composite(done=flag(), terminated=flag(), truncated=flag(), shape=b)

    def _set_seed(self, seed: int | None) -> None:
        self.rng.manual_seed(0 if seed is None else int(seed))

    def _obstacle(self) -> torch.Tensor:
        x = 0.25 * torch.sin(0.4 * self._k.double()).float()
        centre = torch.stack([x, torch.full_like(x, 0.1)], -1)
        return torch.cat([centre, torch.tensor(OBSTACLE_HALF).expand_as(centre)], -1)[..., None, :]

    def _observe(self, reward: bool) -> TensorDictBase:
        b = self.batch_size
        ag = torch.cat([self._puck, torch.zeros(*b, 1)], -1)
        box = torch.cat([self._puck, torch.full((*b, 2), PUCK_HALF)], -1)
        obstacle = self._obstacle()
        gap = (box[..., None, :2] - obstacle[..., :2]).abs() - box[..., None, 2:] - obstacle[..., 2:]
        success = (ag - self._goal).norm(dim=-1, keepdim=True) < self.distance_threshold
        done = (self._k >= self.horizon)[..., None]
        out = {"observation": torch.cat([self._point, self._puck], -1), "achieved_goal": ag,
               "desired_goal": self._goal.clone(), "object_box": box, "obstacle_boxes": obstacle,
               "collision": (gap <= 0).all(-1).any(-1, keepdim=True), "is_success": success,
               "done": done, "terminated": torch.zeros_like(done), "truncated": done}
        if reward:
            out["reward"] = success.float() - 1.0
        if self.from_pixels:
            out["pixels"] = self._render(box, obstacle[..., 0, :])
        return TensorDict(out, batch_size=b)

    def _render(self, puck: torch.Tensor, obstacle: torch.Tensor) -> torch.Tensor:
        """Top view of [-0.5, 0.5]^2: the puck red, the obstacle blue, on grey (image x right, y down)."""
        c = (torch.arange(64) + 0.5) / 64 - 0.5
        x, y = c[None, :], -c[:, None]

        def inside(box):
            bx, by, hx, hy = (box[..., i, None, None] for i in range(4))
            return ((x - bx).abs() <= hx) & ((y - by).abs() <= hy)

        img = torch.full((*self.batch_size, 64, 64, 3), 90, dtype=torch.uint8)
        img[inside(obstacle)] = torch.tensor([40, 60, 220], dtype=torch.uint8)
        img[inside(puck)] = torch.tensor([220, 40, 40], dtype=torch.uint8)
        return img

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        b = self.batch_size
        mask = torch.ones(b, dtype=torch.bool)
        if tensordict is not None and "_reset" in tensordict.keys():
            mask = tensordict["_reset"].reshape(b)
        draw = lambda *s: torch.rand(*b, *s, generator=self.rng) * 0.6 - 0.3  # noqa: E731 (every env draws)
        puck, goal = draw(2), torch.cat([draw(2), torch.zeros(*b, 1)], -1)
        start = None if tensordict is None else tensordict.get("object_start", None)
        if start is not None:
            start = start.to(puck.dtype)
            puck = torch.where(start.isnan().any(-1, keepdim=True), puck, start)
        m = mask[..., None]
        self._puck = torch.where(m, puck, self._puck)
        self._point = torch.where(m, torch.zeros_like(self._point), self._point)
        self._goal = torch.where(m, goal, self._goal)
        self._k = torch.where(mask, 0, self._k)
        return self._observe(reward=False)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        self._goal = tensordict.get("desired_goal", self._goal).clone()    # the goal protocol
        step = 0.05 * tensordict["action"].clamp(-1, 1)
        near = ((self._point - self._puck).norm(dim=-1, keepdim=True) < 2 * PUCK_HALF)
        self._point = self._point + step
        self._puck = self._puck + near * step
        self._k = self._k + 1
        return self._observe(reward=True)
