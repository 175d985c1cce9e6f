"""How much of the energy-based sampling goes to a checkpoint's newest episodes (the parking diagnosis).

Reads a checkpoint folder's replay energies (``<ckpt>/replay/sampler.safetensors``) and write count
(``<ckpt>/replay/replay.json``; the folder is checked against its manifest first when it has one), and
prints, for the newest ``--newest`` stored episodes and for the older ones: their share of the buffer, their
mean energy, the share of zero-energy episodes, and their share of the sampling mass (energy + eps, optionally
mixed with ``--uniform``: :meth:`bbhgg.replay.EnergySampler.weights`); then one JSON line::

    python recipes/replay_energy.py runs/FetchMovingObstacle/bbox_hgg_async/seed1/latest-000140 --newest 2100
"""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import torch
from safetensors.torch import load_file

from bbhgg.replay import EnergySampler
from bbhgg.train.checkpoint import MANIFEST, verify_checkpoint


def energy_shares(ckpt: Path, newest: int, uniform: float = 0.0) -> dict:
    replay = ckpt / "replay"
    if (ckpt / MANIFEST).exists():
        verify_checkpoint(ckpt)                                     # sizes and SHA-256 of every file
    meta = json.loads((replay / "replay.json").read_text())
    n_rows, writes = meta["len"], meta["write_count"]
    stored = load_file(str(replay / "sampler.safetensors"), device="cpu")["episode_energy"]
    sampler = EnergySampler(horizon=meta["horizon"], capacity_episodes=meta["capacity_episodes"], uniform=uniform)
    sampler.load_state_dict({"episode_energy": stored})               # as it draws
    energy = sampler.episode_energy
    n_stored, n_written = n_rows // sampler.horizon, writes // sampler.horizon
    p = sampler.weights(n_stored)
    p = p / p.sum()
    order = (n_written - 1 - torch.arange(n_stored)) % n_stored      # slots, newest first (FIFO)
    groups = {"newest": order[:newest], "older": order[newest:]}
    out = {"checkpoint": str(ckpt), "stored_episodes": n_stored, "uniform": uniform}
    for name, idx in groups.items():
        e = energy[idx]
        out[name] = {"episodes": len(idx), "buffer_share": round(len(idx) / n_stored, 4),
                     "mean_energy": round(e.mean().item(), 4) if len(idx) else None,
                     "zero_energy_share": round((e < 1e-9).double().mean().item(), 4) if len(idx) else None,
                     "sampling_share": round(p[idx].sum().item(), 4)}
    return out


def main(argv: list[str] | None = None) -> dict:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("checkpoint", type=Path, help="a checkpoint folder with its replay buffer (latest-<cycle>)")
    ap.add_argument("--newest", type=int, required=True, help="how many of the newest episodes form the first group")
    ap.add_argument("--uniform", type=float, default=0.0, help="the sampler's uniform share (energy_uniform)")
    args = ap.parse_args(argv)
    out = energy_shares(args.checkpoint, args.newest, args.uniform)
    print("| episodes | buffer share | mean energy | zero-energy share | sampling share |\n|---|---|---|---|---|")
    for name in ("newest", "older"):
        g = out[name]
        print(f"| {name} {g['episodes']} | {g['buffer_share']:.3f} | {g['mean_energy']} | {g['zero_energy_share']} | "
              f"{g['sampling_share']:.4f} |")
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
