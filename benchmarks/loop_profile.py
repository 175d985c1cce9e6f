"""Where the time of one training cycle goes: env physics, rendering, the encoder, the other transforms, the
policy, replay sampling + updates, HGG's matching and the tests, at the paper's schedule (paper Appendix A-B).

The script builds the method's envs exactly as ``recipes/train.py`` does (``make_task_env``; for ``bbox_hgg`` the
pixels, the BboxEncoder and the slot mapping; a randomly initialised encoder when none is trained: it costs the
same), steps a few episodes with clocks around each stage, times ``updates`` DDPG updates on a HER batch from
a buffer of such episodes, and one HGG matching on a full pool (1000 x (T + 1) points, graph distance), and
composes the cycle: ``episodes x T`` collection steps (one batched step of ``episodes`` envs per time step),
``episodes x updates_per_episode`` updates, one matching, ``eval_episodes x T`` test steps.

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/loop_profile.py [--task FetchMovingObstacle] [--method bbox_hgg]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")
sys.path.insert(0, str(Path(__file__).parent))

import torch  # noqa: E402
from _common import emit, machine  # noqa: E402
from tensordict.nn import TensorDictSequential  # noqa: E402
from torchrl.modules import AdditiveGaussianModule, EGreedyModule  # noqa: E402

from bbhgg.hgg import HGGSampler, TrajectoryPool  # noqa: E402
from bbhgg.replay import HindsightReplayBuffer  # noqa: E402
from bbhgg.train.builder import make_agent, make_distance, make_task_env, policy_keys, reward_fn  # noqa: E402
from bbhgg.train.config import parse_config  # noqa: E402
from bbhgg.train.update import ddpg_update, make_optimizers  # noqa: E402

METHODS = {
    "real": {"name": "real", "hgg": True, "distance": "graph", "graph_obstacles": "regions", "state_extension": True,
             "eta": -5.0},
    "bbox_hgg": {"name": "bbox_hgg", "hgg": True, "distance": "graph", "graph_obstacles": "regions",
                 "state_extension": True, "eta": -2.0, "boxes": "encoder"},
}


class Clock:
    """Accumulates the time spent in wrapped callables."""

    def __init__(self) -> None:
        self.s: dict[str, float] = {}

    def wrap(self, name: str, fn):
        def run(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            self.s[name] = self.s.get(name, 0.0) + time.perf_counter() - t0
            return out
        return run


def perception_files(tmp: Path, encoder: str, task: str) -> tuple[str, str]:
    """The trained encoder and index if present, else a random encoder and a plausible index (same cost)."""
    from bbhgg.perception import BboxEncoder

    idx = Path(".cache/perception/index") / f"{task}.json"
    if not Path(encoder).is_file():
        enc = BboxEncoder()
        encoder = str(tmp / "enc.pt")
        torch.save({"config": enc.cfg.to_dict(), "model": enc.state_dict()}, encoder)
    if not idx.is_file():
        (tmp / "index").mkdir(exist_ok=True)
        idx = tmp / "index" / f"{task}.json"
        idx.write_text(json.dumps({"object_slot": 0, "obstacle_slots": [1], "active_slots": [0, 1],
                                   "mean_presence": [1.0] * 5, "shift": [0.0] * 5, "threshold": 0.8}))
    return encoder, str(idx.parent)


def main() -> None:
    p = argparse.ArgumentParser()
    p.add_argument("--task", default="FetchMovingObstacle")
    p.add_argument("--method", default="bbox_hgg", choices=sorted(METHODS))
    p.add_argument("--encoder", default=".cache/perception/bbox/bbox_encoder.pt")
    p.add_argument("--threads", type=int, default=1)
    p.add_argument("--episodes", type=int, default=2, help="profiled collection episodes (batched)")
    p.add_argument("--updates", type=int, default=100)
    args = p.parse_args()
    torch.set_num_threads(args.threads)
    tmp = Path(tempfile.mkdtemp())
    method = dict(METHODS[args.method])
    if method.get("boxes") == "encoder":
        method["encoder"], method["index_dir"] = perception_files(tmp, args.encoder, args.task)
    cfg = parse_config({"task": {"name": args.task}, "method": method})
    K, U = cfg.episodes, cfg.updates_per_episode
    env = make_task_env(cfg, K, seed=0)
    base = env.base_env
    T = base.horizon
    clock = Clock()
    base._step = clock.wrap("env_step_incl_render", base._step)
    if base.from_pixels:
        base.render_pixels = clock.wrap("render", base.render_pixels)
    for t in env.transform:
        t._step = clock.wrap(f"transform:{type(t).__name__}", t._step)
    agent = make_agent(cfg, env)
    spec = env.action_spec_unbatched
    explore = TensorDictSequential(agent.policy, AdditiveGaussianModule(spec, sigma_init=0.2, sigma_end=0.2),
                                   EGreedyModule(spec, eps_init=0.3, eps_end=0.3))
    explore.forward = clock.wrap("policy", explore.forward)
    env.rollout(2, explore, break_when_any_done=False)       # warm-up
    clock.s.clear()
    t0 = time.perf_counter()
    with torch.no_grad():
        batches = [env.rollout(T, explore, auto_reset=True, break_when_any_done=False) for _ in range(args.episodes)]
    steps = args.episodes * T
    per_step = {k: v / steps for k, v in clock.s.items()}
    per_step["collect_total"] = (time.perf_counter() - t0) / steps
    if "render" in per_step:
        per_step["env_physics"] = per_step["env_step_incl_render"] - per_step["render"]

    # replay + updates
    stored = sorted(set(policy_keys(cfg)) | {"achieved_goal", "action", "collision"})
    rb = HindsightReplayBuffer(reward_fn(cfg, base.task.distance_threshold), horizon=T, capacity_episodes=10 * K,
                               batch_size=cfg.batch_size)
    for b in batches:
        rb.extend_episodes(b.select(*stored, ("next", "reward"), ("next", "done"), ("next", "terminated"),
                                    *[("next", k) for k in stored if k != "action"], strict=False))
    agent.normalizer.update(rb.sample())
    opt_a, opt_c = make_optimizers(agent.loss)
    for _ in range(10):
        ddpg_update(agent.loss, rb.sample(), opt_a, opt_c)
    t0 = time.perf_counter()
    for _ in range(args.updates):
        rb.sample()
    sample_s = (time.perf_counter() - t0) / args.updates
    t0 = time.perf_counter()
    for _ in range(args.updates):
        ddpg_update(agent.loss, rb.sample(), opt_a, opt_c)
    update_s = (time.perf_counter() - t0) / args.updates

    # one HGG matching on a full pool
    pool = TrajectoryPool(1000)
    init_keys = [k for k in policy_keys(cfg) if k != "desired_goal"]
    b = batches[0]
    ag = torch.cat([b["achieved_goal"][:, :1], b["next", "achieved_goal"]], 1)
    while len(pool) < 1000:
        pool.extend(ag + torch.randn(1, 1, 3) * 0.01, b[:, 0].select(*init_keys))
    sampler = HGGSampler(pool, lambda td: agent.loss.value(agent.normalizer.normalize(td)).squeeze(-1))
    t0 = time.perf_counter()
    sampler.distance = make_distance(cfg, env, seed=0)
    graph_build_s = time.perf_counter() - t0
    sampler.value_range = (agent.loss.q_min, agent.loss.q_max)
    reset = env.reset()
    sampler.sample(reset["achieved_goal"], reset["desired_goal"])
    t0 = time.perf_counter()
    sampler.sample(reset["achieved_goal"], reset["desired_goal"])
    hgg_s = time.perf_counter() - t0
    env.close()

    # the cycle at the paper's schedule; tests step eval_episodes envs per time step (one batched env)
    collect = T * per_step["collect_total"]
    test = T * per_step["collect_total"] * cfg.eval_episodes / K   # ~linear in envs per batched step
    updates = K * U * update_s
    cycle = {"collect": collect, "updates": updates, "hgg_matching": hgg_s, "test": test}
    total = sum(cycle.values())
    parts = {"env_physics": per_step.get("env_physics", per_step["env_step_incl_render"]),
             "render": per_step.get("render", 0.0), "policy": per_step["policy"],
             **{k.split(":", 1)[1]: v for k, v in per_step.items() if k.startswith("transform:")}}
    print(f"{args.task} {args.method}: one cycle = {K} episodes x {T} steps, {K * U} updates, 1 matching, "
          f"{cfg.eval_episodes} test episodes")
    for k, v in cycle.items():
        print(f"  {k:14s} {v:7.2f} s  ({100 * v / total:4.1f} %)")
    print(f"  {'total':14s} {total:7.2f} s;  one batched step of {K} envs: " +
          ", ".join(f"{k} {1000 * v:.1f} ms" for k, v in parts.items()))
    print(f"  per update: {1000 * update_s:.2f} ms (HER sample {1000 * sample_s:.2f} ms); graph build (once) "
          f"{graph_build_s:.1f} s")
    emit({"benchmark": "loop_profile", "task": args.task, "method": args.method, "threads": args.threads,
          "cycle_seconds": cycle, "cycle_total_seconds": total, "step_ms": {k: 1000 * v for k, v in parts.items()},
          "update_ms": 1000 * update_s, "her_sample_ms": 1000 * sample_s, "graph_build_s": graph_build_s,
          "epoch_minutes": total * cfg.cycles / 60, "machine": machine()})


if __name__ == "__main__":
    main()
