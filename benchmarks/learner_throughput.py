"""Gradient updates per second of the bbhgg DDPG update beside a plain-torch update of the same networks.

Both variants do, per update: draw a HER batch of 256 (80 % relabelled with a future achieved goal of the same
episode, reward recomputed), normalise the inputs, one critic and one actor Adam step (target-Q clip, action L2),
and every 20 updates a soft target update (tau 0.05). Networks: actor and critic 3 x 256 ReLU (docs/design.md),
observation 25 + goal 3, action 4.

* ``bbhgg``: :class:`bbhgg.replay.HindsightReplayBuffer` (TorchRL's HER buffer with the fixes, energy sampler) +
  :class:`bbhgg.objectives.HERDDPGLoss` (a TorchRL ``DDPGLoss``) + TorchRL ``SoftUpdate``;
* ``plain``: the same maths written directly in torch on flat tensors (index arithmetic for HER, hand-written
  losses, ``torch._foreach_lerp_`` for the targets): what a hand-rolled HER+DDPG does.
* ``plain_fused_adam``: the same plain update with torch's fused Adam, the kernel bbhgg's optimisers use (so the
  share of bbhgg's lead that is only the kernel is visible);
* ``plain_fast``: the fastest plain loop written here: ``plain_fused_adam`` with one fused Adam over both
  networks (two parameter groups, one optimiser call) and the current and next inputs normalised in one call;
* ``torchrl_stock``: TorchRL's own ``DDPGLoss`` forward (parameters swapped in and out per call) on the same
  batch, for reference (the notes measured it at about 0.75 of plain torch).

* ``bbhgg_energy``: ``bbhgg`` with the energy-based prioritisation the training recipe uses by default
  (``energy=True``): more work than the plain loops' uniform draw, so not in the headline;
* ``bbhgg_update_only`` / ``plain_fast_update_only``: the update alone on one fixed sampled batch (no replay
  draw), to split the gap between the learner's maths and the replay buffer's draw;
* ``bbhgg_bf16`` / ``bbhgg_bf16_update_only``: ``bbhgg`` / ``bbhgg_update_only`` with the learner's
  ``precision=bfloat16`` (the forward under bfloat16 autocast, output layers, parameters and Adam in float32; a
  copy of the networks): ``bf16_update_speedup`` = ``bbhgg_bf16`` / ``bbhgg`` updates per second, and
  ``bf16_native`` whether this CPU computes bf16 natively (where it does not, bf16 is emulated and slower: the
  learner's ``precision=auto`` then keeps float32).

The same work per update in the headline pair: the plain loops draw uniformly over the stored transitions, so
``bbhgg`` uses the buffer's uniform sampler (``energy=False``); every variant runs on one torch thread
(``--threads``). The variants run round-robin in one process; ``ratio_vs_plain_torch`` = bbhgg / plain updates
per second (the plain update with torch's default Adam, as a hand-written HER+DDPG has it);
``ratio_vs_plain_torch_fused_adam`` against the plain update with the same fused Adam; ``ratio_vs_plain_fused``
(the headline, target at least 0.95) against the faster of ``plain_fused_adam`` and ``plain_fast``, the fastest
plain-torch loop this script has; ``ratio_vs_plain_fused_energy`` the same for ``bbhgg_energy``;
``update_only_ratio`` = ``bbhgg_update_only`` / ``plain_fast_update_only``. Each variant's figure is also given
in this thread's CPU seconds (``*_cpu_ms``, ``time.thread_time``), which other processes on a loaded host
disturb less than wall-clock.

How close the update is to this CPU's matrix-multiply rate: ``update_flops`` is the multiply-add work of one
``bbhgg_update_only`` (:class:`ProductFlops`, with ``torch.utils.flop_counter``'s formulas: the matrix products of the
forward and backward passes, 2 FLOP per multiply-add; the elementwise work and Adam are not counted), ``update_gflops`` that work over its
measured time, and ``gemm_gflops`` the rate of one of the networks' hidden-layer products alone (``addmm`` of a
``[batch, 256]`` input and a ``256 x 256`` weight, timed round-robin with the variants), with
``gemm_gflops_large`` (a 1024 x 1024 product: the core's rate on large matrices) beside it;
``update_share_of_gemm`` = ``update_gflops / gemm_gflops``: near 1, the update is as fast as its products alone
allow at this precision and thread count, and only fewer products, a lower precision or more cores make it faster.

    python benchmarks/learner_throughput.py [--threads 1] [--updates 200] [--rounds 5]
"""
from __future__ import annotations

import argparse
import copy
import os
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

import torch  # noqa: E402
from _common import emit, interleaved, machine  # noqa: E402
from tensordict import TensorDict  # noqa: E402
from torch.utils._python_dispatch import TorchDispatchMode  # noqa: E402
from torch.utils.flop_counter import flop_registry  # noqa: E402
from torchrl.objectives import SoftUpdate  # noqa: E402

from bbhgg._precision import native_bf16  # noqa: E402
from bbhgg.modules import InputNormalizer, make_actor_critic  # noqa: E402
from bbhgg.objectives import HERDDPGLoss  # noqa: E402
from bbhgg.replay import HindsightReplayBuffer, goal_reward  # noqa: E402
from bbhgg.train.update import ddpg_update, make_optimizers  # noqa: E402

T, N_EP, B, OBS, GOAL, ACT = 50, 1000, 256, 25, 3, 4


def episodes(n: int) -> TensorDict:
    done = torch.arange(T).eq(T - 1).expand(n, T)[..., None]
    ag = torch.cumsum(torch.randn(n, T + 1, 3) * 0.01, 1)
    return TensorDict({
        "observation": torch.randn(n, T, OBS), "desired_goal": torch.randn(n, T, GOAL) * 0.1,
        "achieved_goal": ag[:, :-1], "action": torch.rand(n, T, ACT) * 2 - 1,
        "next": {"observation": torch.randn(n, T, OBS), "desired_goal": torch.randn(n, T, GOAL) * 0.1,
                 "achieved_goal": ag[:, 1:], "reward": -torch.ones(n, T, 1), "done": done.clone(),
                 "truncated": done.clone(), "terminated": torch.zeros(n, T, 1, dtype=torch.bool)},
    }, [n, T])


class Plain:
    """Hand-written HER sampling and DDPG update on flat tensors."""

    def __init__(self, data: TensorDict, actor: torch.nn.Module, critic: torch.nn.Module, norm, fused: bool = False,
                 fast: bool = False) -> None:
        flat = data.reshape(-1)
        self.obs, self.obs2 = flat["observation"], flat["next", "observation"]
        self.goal, self.ag2 = flat["desired_goal"], flat["next", "achieved_goal"]
        self.act, self.n = flat["action"], flat.shape[0]
        self.actor, self.critic = actor, critic
        self.t_actor, self.t_critic = copy.deepcopy(actor), copy.deepcopy(critic)
        for p in list(self.t_actor.parameters()) + list(self.t_critic.parameters()):
            p.requires_grad_(False)
        self.norm = norm
        kw = {"fused": True} if fused else {}
        self.fast = fast
        if fast:   # one optimiser, one (fused) call for both networks
            self.opt_a = torch.optim.Adam([{"params": list(actor.parameters()), "lr": 1e-3},
                                           {"params": list(critic.parameters()), "lr": 1e-3}], **kw)
            self.opt_c = None
        else:
            self.opt_a = torch.optim.Adam(actor.parameters(), 1e-3, **kw)
            self.opt_c = torch.optim.Adam(critic.parameters(), 1e-3, **kw)
        self.k = 0

    def sample(self):
        idx = torch.randint(self.n, (B,))
        t = idx % T
        n_her = int(0.8 * B)
        future = idx[:n_her] + (torch.rand(n_her) * (T - t[:n_her])).long()   # ag_{t+1..T} of the same episode
        goal = self.goal[idx].clone()
        goal[:n_her] = self.ag2[future]
        reward = ((self.ag2[idx] - goal).norm(dim=-1, keepdim=True) < 0.05).float() - 1.0
        return self.obs[idx], self.obs2[idx], goal, self.act[idx], reward

    def update(self):
        obs, obs2, goal, act, reward = self.sample()
        if self.fast:
            x, x2 = self.norm(torch.cat([torch.cat([obs, goal], -1), torch.cat([obs2, goal], -1)])).chunk(2)
        else:
            x = self.norm(torch.cat([obs, goal], -1))
            x2 = self.norm(torch.cat([obs2, goal], -1))
        with torch.no_grad():
            q2 = self.t_critic(x2, self.t_actor(x2)).clamp(-50.0, 0.0)
            y = reward + 0.98 * q2
        loss_q = (self.critic(x, act) - y).pow(2).mean()
        for p in self.critic.parameters():
            p.requires_grad_(False)
        pi = self.actor(x)
        loss_pi = -self.critic(x, pi).mean() + pi.pow(2).mean()
        for p in self.critic.parameters():
            p.requires_grad_(True)
        for opt in (self.opt_a, self.opt_c):
            if opt is not None:
                opt.zero_grad(set_to_none=True)
        (loss_q + loss_pi).backward()
        for opt in (self.opt_a, self.opt_c):
            if opt is not None:
                opt.step()
        self.k += 1
        if self.k % 20 == 0:
            with torch.no_grad():
                for src, dst in ((self.actor, self.t_actor), (self.critic, self.t_critic)):
                    torch._foreach_lerp_(list(dst.parameters()), list(src.parameters()), 0.05)


class ProductFlops(TorchDispatchMode):
    """Counts the FLOPs of the matrix products run inside it, with ``torch.utils.flop_counter``'s formulas.

    ``FlopCounterMode`` itself cannot be used here: its module tracker tests TensorDict inputs for truth.
    """

    def __init__(self) -> None:
        super().__init__()
        self.flops = 0

    def __torch_dispatch__(self, func, types, args=(), kwargs=None):
        kwargs = kwargs or {}
        out = func(*args, **kwargs)
        formula = flop_registry.get(func._overloadpacket)
        if formula is not None:
            self.flops += formula(*args, **kwargs, out_val=out)
        return out


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--updates", type=int, default=200, help="updates per timed block")
    p.add_argument("--rounds", type=int, default=5)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    torch.manual_seed(0)
    data = episodes(N_EP)

    # bbhgg
    rb = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=N_EP, energy=False, batch_size=B)
    rb.extend_episodes(data)
    rb_energy = HindsightReplayBuffer(goal_reward(), horizon=T, capacity_episodes=N_EP, energy=True, batch_size=B)
    rb_energy.extend_episodes(data)
    norm = InputNormalizer(["observation", "desired_goal"], [OBS, GOAL])
    norm.update(rb.sample())
    policy, actor, critic = make_actor_critic(norm, ACT)
    loss = HERDDPGLoss(actor, critic, norm)
    up = SoftUpdate(loss, tau=0.05)
    opt_a, opt_c = make_optimizers(loss)
    state = {"k": 0}

    def bbhgg_update(buffer=rb):
        ddpg_update(loss, buffer.sample(), opt_a, opt_c)
        state["k"] += 1
        if state["k"] % 20 == 0:
            up.step()

    fixed = rb.sample()
    loss16 = copy.deepcopy(loss)                    # the same networks, trained apart in bf16 (timing only)
    opt_a16, opt_c16 = make_optimizers(loss16)

    def bbhgg_bf16(batch=None):
        ddpg_update(loss16, rb.sample() if batch is None else batch, opt_a16, opt_c16, dtype=torch.bfloat16)

    def bbhgg_update_only():
        ddpg_update(loss, fixed, opt_a, opt_c)
        state["k"] += 1
        if state["k"] % 20 == 0:
            up.step()

    # TorchRL's stock DDPGLoss path (parameter swapping per call) on the same batches, for reference
    def stock_update():
        td = rb.sample()
        td["policy_input"] = norm.normalize(td)
        td["next", "policy_input"] = norm.normalize(td, ("next",))
        lv, _ = loss.loss_value(td)
        la, _ = loss.loss_actor(td)
        opt_a.zero_grad(set_to_none=True)
        opt_c.zero_grad(set_to_none=True)
        (la + lv).backward()
        opt_a.step()
        opt_c.step()

    # plain torch: same architecture, fresh copies
    plain = Plain(data, copy.deepcopy(actor.module), copy.deepcopy(critic.module), copy.deepcopy(norm.norm))
    # the same with torch's fused Adam (what bbhgg's make_optimizers uses), so the gain of the kernel is visible
    plain_fused = Plain(data, copy.deepcopy(actor.module), copy.deepcopy(critic.module), copy.deepcopy(norm.norm),
                        fused=True)
    plain_fast = Plain(data, copy.deepcopy(actor.module), copy.deepcopy(critic.module), copy.deepcopy(norm.norm),
                       fused=True, fast=True)

    plain_fixed = Plain(data, copy.deepcopy(actor.module), copy.deepcopy(critic.module), copy.deepcopy(norm.norm),
                        fused=True, fast=True)
    fixed_plain = plain_fixed.sample()
    plain_fixed.sample = lambda: fixed_plain

    # the multiply-add work of one update, and the rate of the networks' hidden-layer product alone
    with ProductFlops() as counter:
        bbhgg_update_only()
    update_flops = counter.flops
    hidden_x, hidden_w, hidden_b = torch.randn(B, 256), torch.randn(256, 256), torch.randn(256)
    large = torch.randn(1024, 1024)
    gemm_per_update = max(1, round(update_flops / (2 * B * 256 * 256)))   # as much product work as an update

    def hidden_gemm():
        for _ in range(gemm_per_update):
            torch.addmm(hidden_b, hidden_x, hidden_w)

    def large_gemm():
        torch.mm(large, large)

    cpu = {}

    def block(name, fn):
        def run():
            c0 = time.thread_time()
            for _ in range(args.updates):
                fn()
            cpu.setdefault(name, []).append((time.thread_time() - c0) / args.updates)
        return run

    variants = {"bbhgg": bbhgg_update, "plain": plain.update, "plain_fused_adam": plain_fused.update,
                "plain_fast": plain_fast.update, "torchrl_stock": stock_update,
                "bbhgg_energy": lambda: bbhgg_update(rb_energy), "bbhgg_update_only": bbhgg_update_only,
                "plain_fast_update_only": plain_fixed.update, "hidden_gemm": hidden_gemm, "large_gemm": large_gemm,
                "bbhgg_bf16": bbhgg_bf16, "bbhgg_bf16_update_only": lambda: bbhgg_bf16(fixed)}
    for fn in variants.values():  # warm up
        for _ in range(10):
            fn()
    load0 = os.getloadavg()[0]
    t = interleaved({k: block(k, fn) for k, fn in variants.items()}, repeat=1, rounds=args.rounds)
    ups = {k: args.updates / v for k, v in t.items()}
    cpu_ms = {k: 1000 * statistics.median(v) for k, v in cpu.items()}
    for k, v in ups.items():
        print(f"{k:22s} {v:7.1f} calls/s  ({1000 / v:.2f} ms per call, {cpu_ms[k]:.2f} ms of CPU)")
    update_gflops = update_flops * ups["bbhgg_update_only"] / 1e9
    gemm_gflops = gemm_per_update * 2 * B * 256 * 256 * ups["hidden_gemm"] / 1e9
    gemm_gflops_large = 2 * 1024 ** 3 * ups["large_gemm"] / 1e9
    print(f"update: {update_flops / 1e6:.0f} MFLOP of products, {update_gflops:.1f} GFLOP/s; the hidden-layer "
          f"product alone {gemm_gflops:.1f} GFLOP/s, a 1024 x 1024 product {gemm_gflops_large:.1f} GFLOP/s")
    best_plain = max(ups["plain_fused_adam"], ups["plain_fast"])
    best_plain_cpu = min(cpu_ms["plain_fused_adam"], cpu_ms["plain_fast"])
    emit({"benchmark": "learner_throughput", "threads": args.threads, "batch": B,
          "loadavg_1min_at_timing_start": load0,
          "ratio_vs_plain_fused_energy": ups["bbhgg_energy"] / best_plain,
          "update_only_ratio": ups["bbhgg_update_only"] / ups["plain_fast_update_only"],
          "ratio_vs_plain_fused_cpu": best_plain_cpu / cpu_ms["bbhgg"],
          "update_only_ratio_cpu": cpu_ms["plain_fast_update_only"] / cpu_ms["bbhgg_update_only"],
          "cpu_ms_per_update": cpu_ms,
          "bbhgg_updates_per_s": ups["bbhgg"], "plain_updates_per_s": ups["plain"],
          "torchrl_stock_updates_per_s": ups["torchrl_stock"],
          "plain_fused_adam_updates_per_s": ups["plain_fused_adam"],
          "ratio_vs_plain_torch": ups["bbhgg"] / ups["plain"],
          "ratio_vs_plain_torch_fused_adam": ups["bbhgg"] / ups["plain_fused_adam"],
          "plain_fast_updates_per_s": ups["plain_fast"],
          "ratio_vs_plain_fused": ups["bbhgg"] / best_plain,
          "stock_ratio_vs_plain_torch": ups["torchrl_stock"] / ups["plain"],
          "update_flops": update_flops, "update_gflops": update_gflops, "gemm_gflops": gemm_gflops,
          "gemm_gflops_large": gemm_gflops_large, "update_share_of_gemm": update_gflops / gemm_gflops,
          "bf16_native": native_bf16(), "bf16_update_speedup": ups["bbhgg_bf16"] / ups["bbhgg"],
          "bf16_update_only_speedup": ups["bbhgg_bf16_update_only"] / ups["bbhgg_update_only"],
          "machine": machine()})


if __name__ == "__main__":
    main()
