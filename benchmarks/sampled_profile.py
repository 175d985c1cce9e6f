"""Where a running training process spends its time, from a py-spy sample file: the share of samples whose stack
holds each stage's function (inclusive; stages can nest, so shares need not add up to 1).

Sample a live run for two minutes (py-spy is not a dependency: ``pip install py-spy``), then read the file:

    py-spy record --pid <recipes/train.py pid> --duration 120 --rate 50 --nonblocking --format raw -o spy.txt
    python benchmarks/sampled_profile.py spy.txt
"""
from __future__ import annotations

import argparse
import sys
from collections import Counter
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))
from _common import emit, machine  # noqa: E402

# stage -> the function (py-spy's qualified name) whose frames it counts
STAGES = {
    "collection (env rollout)": "EnvBase.rollout",
    "  rendering": "TopViewRenderer.render",
    "  BboxEncoder": "BboxEncoder.encode",
    "  MuJoCo batched step": "Batch.step",
    "DDPG updates": "ddpg_update",
    "  replay sampling": "ReplayBuffer.sample",
    "  loss forward": "HERDDPGLoss.forward",
    "  backward": "_engine_run_backward",
    "Linear.forward (anywhere)": "Linear.forward",
    "Conv2d forward (anywhere)": "Conv2d._conv_forward",
}


def shares(lines) -> tuple[int, dict[str, float]]:
    """Total samples and each stage's inclusive share, from py-spy ``--format raw`` lines (``f1;f2;... count``)."""
    hits, total = Counter(), 0
    for line in lines:
        line = line.rstrip()
        if not line:
            continue                            # (a sample with no Python stack is " <count>": counted, no stage)
        stack, n = line.rsplit(" ", 1)
        total += int(n)
        names = {frame.split(" (", 1)[0] for frame in stack.split(";")}
        for stage, fn in STAGES.items():
            if fn in names:
                hits[stage] += int(n)
    return total, {stage: hits[stage] / max(total, 1) for stage in STAGES}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("samples", type=Path, help="a py-spy --format raw file")
    args = ap.parse_args()
    total, share = shares(args.samples.read_text().split("\n"))   # not splitlines(): frames may hold \x1c-\x1e
    print(f"{total} samples")
    for stage, s in share.items():
        print(f"{stage:32s} {100 * s:5.1f} %")
    emit({"benchmark": "sampled_profile", "samples": total, "shares": {k.strip(): round(v, 3) for k, v in share.items()},
          "machine": machine()})


if __name__ == "__main__":
    main()
