"""The shared test base of bbhgg's transforms, after TorchRL's own (``test/test_transforms.py``, ``TransformBase``).

A test class per transform subclasses :class:`TransformBase` and says how to build the transform
(:meth:`TransformBase.make_transform`), which transforms must run before it (:meth:`TransformBase.upstream`) and
what the transform writes (:attr:`TransformBase.out_keys`). The base then checks it on the third-party
:class:`~pointenv.PointPusherEnv` (and on bbhgg's own env): specs (``check_env_specs``) in a single env, in a
``SerialEnv`` and a ``ParallelEnv`` (two workers, each way round), partial resets (the goals of the envs not reset
never change, and their rewards follow their own goals), a rollout, a replay buffer, ``Compose``, an
``nn.Sequential`` model, the inverse, and synthetic tensordicts of batch shapes ``[]``, ``[3]`` and ``[2, 3]``.
"""
from __future__ import annotations

import functools

import pytest
import torch
from tensordict import TensorDict, TensorDictBase
from torch import nn
from torchrl.data import LazyTensorStorage, ReplayBuffer
from torchrl.envs import Compose, EnvBase, ParallelEnv, SerialEnv, TransformedEnv
from torchrl.envs.utils import check_env_specs, step_mdp

from pointenv import PointPusherEnv

SHAPES = [(), (3,), (2, 3)]


def _env(batch_size, from_pixels, upstream, transform=None, seed=0):
    """Module level (a ParallelEnv worker builds it from a pickled partial)."""
    env = PointPusherEnv(batch_size, from_pixels=from_pixels, seed=seed)
    ts = [t() for t in upstream] + ([transform()] if transform is not None else [])
    return TransformedEnv(env, Compose(*ts)) if ts else env


class TransformBase:
    """Subclass and set :attr:`factory` and :attr:`out_keys`; optionally :attr:`upstream_factories` and the flags."""

    #: builds the transform: a picklable callable (a ParallelEnv worker calls it)
    factory = None
    #: builds the transforms that must run before it (picklable callables)
    upstream_factories: tuple = ()
    #: the keys the transform writes under ``"next"`` of a step
    out_keys: list = []
    #: the keys it writes at the root of a reset (defaults to ``out_keys``)
    reset_out_keys: list | None = None
    #: the env renders ``pixels`` (the perception transforms)
    from_pixels: bool = False
    #: a goal transform: it replaces ``desired_goal`` at reset (the partial-reset test then checks that the goals
    #: of the envs not reset are unchanged while those reset got new ones)
    goal_transform: bool = False
    #: the transform writes its keys when called on a tensordict (``forward``); a reset-only transform does not
    writes_offline: bool = True

    # ------------------------------------------------------------------------------------------ to override
    def make_transform(self):
        return type(self).factory()

    def upstream(self) -> list:
        """Factories of the transforms that must run before this one (e.g. the encoder before the slots)."""
        return list(self.upstream_factories)

    def check_values(self, td: TensorDictBase) -> None:
        """Extra checks of a transformed reset or step (a level of a tensordict)."""

    # ------------------------------------------------------------------------------------------------ helpers
    def env_fn(self, batch_size=(2,), *, transform: bool = True, seed: int = 0):
        return functools.partial(_env, tuple(batch_size), self.from_pixels, tuple(self.upstream()),
                                 type(self).factory if transform else None, seed)

    def synthetic(self, shape) -> TensorDictBase:
        """A tensordict of batch shape ``shape`` with the keys the transform reads, root and ``"next"``: a two-step
        rollout of the env (with the upstream transforms) at that batch shape, its first step."""
        env = self.env_fn(shape, transform=False)()
        td = env.rollout(2, break_when_any_done=False)
        env.close()
        return td[..., 0]

    def assert_written(self, td: TensorDictBase, batch, keys=None) -> None:
        for key in self.out_keys if keys is None else keys:
            assert key in td.keys(True), f"{key} missing"
            assert td.get(key).shape[:len(batch)] == torch.Size(batch)

    # ---------------------------------------------------------------------------------------- the env checks
    def test_single_trans_env_check(self):
        env = self.env_fn((2,))()
        check_env_specs(env, seed=0)
        for key in self.out_keys:
            assert key in env.observation_spec.keys(True) or key in env.full_reward_spec.keys(True)
        env.close()

    def test_serial_trans_env_check(self):
        env = SerialEnv(2, self.env_fn((2,)))
        check_env_specs(env, seed=0)
        env.close()

    @pytest.mark.slow
    def test_parallel_trans_env_check(self):
        env = ParallelEnv(2, self.env_fn((2,)))
        try:
            check_env_specs(env, seed=0)
            self._partial_resets(env)
        finally:
            env.close()

    def test_trans_serial_env_check(self):
        env = TransformedEnv(SerialEnv(2, self.env_fn((2,), transform=False)), self.make_transform())
        check_env_specs(env, seed=0)
        env.close()

    @pytest.mark.slow
    def test_trans_parallel_env_check(self):
        env = TransformedEnv(ParallelEnv(2, self.env_fn((2,), transform=False)), self.make_transform())
        try:
            check_env_specs(env, seed=0)
            self._partial_resets(env)
        finally:
            env.close()

    @pytest.mark.parametrize("shape", SHAPES)
    def test_transform_env(self, shape):
        env = self.env_fn(shape)()
        check_env_specs(env, seed=0)
        td = env.rollout(4, break_when_any_done=False)
        self.assert_written(td, (*shape, 4), self._reset_keys)
        self.assert_written(td["next"], (*shape, 4))
        self.check_values(td["next"][..., -1])
        env.close()

    @pytest.mark.parametrize("nested", ["serial", "trans_serial"])
    def test_partial_resets_keep_the_other_goals(self, nested):
        env = (SerialEnv(2, self.env_fn((3,))) if nested == "serial" else
               TransformedEnv(SerialEnv(2, self.env_fn((3,), transform=False)), self.make_transform()))
        self._partial_resets(env)
        env.close()

    def _partial_resets(self, env: EnvBase) -> None:
        """Reset some envs of a ``[2, n]`` batch twice: the goals of the others stay, and every env's reward is
        computed against its own goal (the goal protocol)."""
        torch.manual_seed(0)
        td = env.rand_step(env.reset())
        shape = env.batch_size
        for flags in ([True] + [False] * (shape.numel() - 1), [False, True] * (shape.numel() // 2)):
            cur = step_mdp(td)
            mask = torch.tensor(flags).reshape(*shape, 1)
            cur.set("_reset", mask)
            before = cur.clone()                   # (env.reset updates its input in place)
            out = env.reset(cur)
            keep = ~mask.squeeze(-1)
            assert torch.equal(out["desired_goal"][keep], before["desired_goal"][keep]), "a goal of an env not reset moved"
            assert torch.equal(out["achieved_goal"][keep], before["achieved_goal"][keep])
            if self.goal_transform:
                assert not torch.equal(out["desired_goal"][~keep], before["desired_goal"][~keep]), "no new goal"
            self.assert_written(out, shape, self._reset_keys)
            td = env.rand_step(out)
            nxt = td["next"]
            assert torch.equal(nxt["desired_goal"], out["desired_goal"])
            d = (nxt["achieved_goal"] - out["desired_goal"]).norm(dim=-1, keepdim=True)
            assert torch.equal(nxt["is_success"], d < 0.05)
            self.assert_written(nxt, shape)

    @property
    def _reset_keys(self) -> list:
        return self.out_keys if self.reset_out_keys is None else self.reset_out_keys

    @property
    def _offline_keys(self) -> list:
        """Where ``forward`` writes on a transition: the reset keys at the root and the step keys under next."""
        return list(self._reset_keys) + [("next", k) if isinstance(k, str) else ("next", *k) for k in self.out_keys]

    def test_bbhgg_env(self):
        """The same transform on bbhgg's own env (what training uses)."""
        from bbhgg.envs import make_env

        base = make_env("FetchMovingObstacle", 2, seed=0, from_pixels=self.from_pixels)
        ts = [t() for t in self.upstream()] + [self.make_transform()]
        env = TransformedEnv(base, Compose(*ts))
        check_env_specs(env, seed=0)
        env.close()

    # ------------------------------------------------------------------------------------ without an env
    @pytest.mark.parametrize("shape", SHAPES)
    def test_transform_no_env(self, shape):
        td = self.synthetic(shape)
        out = self.make_transform()(td.clone())
        assert out.batch_size == torch.Size(shape)
        if self.writes_offline:
            self.assert_written(out, shape, self._offline_keys)
            self.check_values(out["next"])
        else:
            assert (out == td).all()

    @pytest.mark.parametrize("shape", SHAPES)
    def test_transform_compose(self, shape):
        td = self.synthetic(shape)
        torch.manual_seed(0)
        a = self.make_transform()(td.clone())
        torch.manual_seed(0)
        b = Compose(self.make_transform())(td.clone())
        assert (a == b).all()

    def test_transform_model(self):
        td = self.synthetic((3,))
        torch.manual_seed(0)
        a = self.make_transform()(td.clone())
        torch.manual_seed(0)
        b = nn.Sequential(self.make_transform(), nn.Identity())(td.clone())
        assert (a == b).all()

    @pytest.mark.parametrize("rbtype", [ReplayBuffer])
    def test_transform_rb(self, rbtype):
        data = self.synthetic((6,))
        rb = rbtype(storage=LazyTensorStorage(10), batch_size=4, transform=self.make_transform())
        rb.extend(data)
        sample = rb.sample()
        assert sample.batch_size == torch.Size([4])
        if self.writes_offline:
            self.assert_written(sample, (4,), self._offline_keys)

    def test_transform_inverse(self):
        """None of these transforms has an inverse: ``inv`` leaves an action tensordict as it is."""
        t = self.make_transform()
        td = TensorDict({"action": torch.rand(3, 2)}, [3])
        assert t.in_keys_inv == [] and torch.equal(t.inv(td.clone())["action"], td["action"])

