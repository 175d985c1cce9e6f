"""BboxEncoderTransform's cost per frame for several encoders, side by side in one process (issue 5).

Each encoder file is timed as ``perception_quality.py``'s encoder cost (a batch of ``--n-envs`` FetchMovingCom frames,
one thread, median of ``--rounds`` rounds of 10 calls), round-robin ``--repeats`` times, so that a noisy machine
shifts all of them alike. Last line: one JSON object, ms per frame per encoder (median over the repeats).

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/encoder_cost.py bbhgg/perception/assets/bbox_encoder.pt \\
        .cache/perception/bbox_edge/bbox_encoder.pt
"""
from __future__ import annotations

import argparse
import statistics
import sys
from pathlib import Path

import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
import perception_quality as pq  # noqa: E402
from _common import emit, machine  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("encoders", nargs="+", help="bbox_encoder.pt files")
    ap.add_argument("--n-envs", type=int, default=32)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    torch.set_num_threads(1)
    times = {p: [] for p in args.encoders}
    for _ in range(args.repeats):
        for p in args.encoders:
            times[p].append(pq.encoder_cost(p, args.n_envs, rounds=args.rounds))
    print(f"# encoder cost — {machine()} — one thread, n_envs {args.n_envs}")
    for p, t in times.items():
        print(f"{p}: {statistics.median(t):.3f} ms per frame (repeats {', '.join(f'{x:.3f}' for x in t)})")
    emit({"ms_per_frame": {p: statistics.median(t) for p, t in times.items()}, "n_envs": args.n_envs})


if __name__ == "__main__":
    main()
