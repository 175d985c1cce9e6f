"""BboxEncoderTransform's cost per frame for several encoders, side by side in one process (issue 5).

Each encoder file is timed as ``perception_quality.py``'s encoder cost (a batch of ``--n-envs`` FetchMovingCom frames,
``--threads`` threads (default one), median of ``--rounds`` rounds of 10 calls), round-robin ``--repeats`` times, so that a noisy machine
shifts all of them alike. ``--layouts`` times each encoder in both memory layouts of its convs (``channels_last``,
the default of :class:`~bbhgg.perception.BboxEncoder`, and ``nchw``, the layout before it), interleaved the same
way, and adds ``channels_last_speedup`` (NCHW time over channels_last time, per encoder). ``--chunks 0 2 4 8`` times
each encoder with its convs on that many images at a time (:attr:`~bbhgg.perception.BboxEncoder.conv_chunk`; 0:
the whole batch at once, as before chunks), checks that every chunk size gives the same boxes and presence bit for
bit, and adds ``chunk_speedup`` (the whole batch's time over each chunk size's). Both the wall-clock and
this process's CPU time per frame are recorded: on a shared host the CPU time is the steadier of the two. Last
line: one JSON object, ms per frame per encoder (median over the repeats).

    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/encoder_cost.py bbhgg/perception/assets/bbox_encoder.pt \\
        .cache/perception/bbox_edge/bbox_encoder.pt [--layouts]
    MUJOCO_GL=egl LP_NUM_THREADS=0 python benchmarks/encoder_cost.py bbhgg/perception/assets/bbox_encoder.pt \
        --n-envs 50 --chunks 0 2 4 8 [--threads 2]
"""
from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("LP_NUM_THREADS", "0")

import torch  # noqa: E402
from tensordict import TensorDict  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from _common import emit, machine  # noqa: E402

from bbhgg.envs import make_env  # noqa: E402
from bbhgg.transforms import BboxEncoderTransform  # noqa: E402


def frames(n_envs: int) -> TensorDict:
    """One reset's pixels of ``n_envs`` FetchMovingCom envs (as ``perception_quality.encoder_cost``)."""
    env = make_env("FetchMovingCom", n_envs, from_pixels=True, seed=0, nthread=1)
    pixels = env.reset()["pixels"]
    env.close()
    return TensorDict({"pixels": pixels}, [n_envs])


def cost(transform: BboxEncoderTransform, td: TensorDict, rounds: int) -> tuple[float, float]:
    """Median ms per frame over ``rounds`` rounds of 10 calls: (wall-clock, this process's CPU time)."""
    wall, cpu = [], []
    for _ in range(rounds):
        t0, c0 = time.perf_counter(), time.process_time()
        for _ in range(10):
            transform._call(td)
        wall.append((time.perf_counter() - t0) / 10)
        cpu.append((time.process_time() - c0) / 10)
    n = td.shape[0]
    return statistics.median(wall) * 1000 / n, statistics.median(cpu) * 1000 / n


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("encoders", nargs="+", help="bbox_encoder.pt files")
    ap.add_argument("--n-envs", type=int, default=32)
    ap.add_argument("--rounds", type=int, default=15)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--layouts", action="store_true", help="time channels_last and NCHW convs side by side")
    ap.add_argument("--chunks", type=int, nargs="+", default=None,
                    help="conv chunk sizes to time side by side (0: the whole batch)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args()
    if args.layouts and args.chunks:
        ap.error("--layouts and --chunks: one comparison at a time")
    torch.set_num_threads(args.threads)
    td = frames(args.n_envs)
    variants = {}
    for p in args.encoders:
        for layout in (("channels_last", "nchw") if args.layouts else ("channels_last",)):
            for chunk in (args.chunks or [None]):
                t = BboxEncoderTransform(p)
                t.encoder.channels_last = layout == "channels_last"
                if chunk is not None:
                    t.encoder.conv_chunk = chunk
                for _ in range(3):
                    t._call(td)
                name = f"{p} [{layout}]" if args.layouts else f"{p} [chunk {chunk}]" if chunk is not None else p
                variants[name] = t
    if args.chunks:    # the same boxes and presence, bit for bit, at every chunk size
        for p in args.encoders:
            ref = variants[f"{p} [chunk {args.chunks[0]}]"].encode(td["pixels"])
            for chunk in args.chunks[1:]:
                got = variants[f"{p} [chunk {chunk}]"].encode(td["pixels"])
                if not all(torch.equal(x, y) for x, y in zip(ref, got)):
                    raise SystemExit(f"{p}: chunk {chunk} changes the outputs against chunk {args.chunks[0]}")
    if args.layouts:   # the same boxes in both layouts
        for p in args.encoders:
            a, b = variants[f"{p} [channels_last]"].encode(td["pixels"]), variants[f"{p} [nchw]"].encode(td["pixels"])
            for x, y in zip(a, b):
                torch.testing.assert_close(x, y, rtol=1e-5, atol=1e-5)
    wall = {k: [] for k in variants}
    cpu = {k: [] for k in variants}
    for _ in range(args.repeats):
        for k, t in variants.items():
            w, c = cost(t, td, args.rounds)
            wall[k].append(w)
            cpu[k].append(c)
    m = machine()
    print(f"# encoder cost — {m} — {args.threads} thread(s), n_envs {args.n_envs}")
    for k in variants:
        print(f"{k}: {statistics.median(wall[k]):.3f} ms per frame wall-clock, {statistics.median(cpu[k]):.3f} ms CPU "
              f"(repeats {', '.join(f'{x:.3f}' for x in wall[k])})")
    out = {"ms_per_frame": {k: statistics.median(v) for k, v in wall.items()},
           "cpu_ms_per_frame": {k: statistics.median(v) for k, v in cpu.items()}, "n_envs": args.n_envs,
           "threads": args.threads, "machine": m}
    if args.layouts:
        out["channels_last_speedup"] = {p: out["ms_per_frame"][f"{p} [nchw]"] / out["ms_per_frame"][f"{p} [channels_last]"]
                                        for p in args.encoders}
        out["channels_last_cpu_speedup"] = {
            p: out["cpu_ms_per_frame"][f"{p} [nchw]"] / out["cpu_ms_per_frame"][f"{p} [channels_last]"]
            for p in args.encoders}
    if args.chunks and 0 in args.chunks:
        out["chunk_speedup"] = {p: {str(c): out["ms_per_frame"][f"{p} [chunk 0]"] / out["ms_per_frame"][f"{p} [chunk {c}]"]
                                    for c in args.chunks if c} for p in args.encoders}
        out["chunk_cpu_speedup"] = {
            p: {str(c): out["cpu_ms_per_frame"][f"{p} [chunk 0]"] / out["cpu_ms_per_frame"][f"{p} [chunk {c}]"]
                for c in args.chunks if c} for p in args.encoders}
    emit(out)


if __name__ == "__main__":
    main()
