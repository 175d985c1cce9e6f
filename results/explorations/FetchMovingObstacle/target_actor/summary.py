"""The means quoted in docs/results.md from this folder's ddpg outputs: python summary.py"""
import json
from pathlib import Path

here = Path(__file__).parent
runs = [json.loads(f.read_text().strip().splitlines()[-1])["checkpoints"] for f in sorted(here.glob("ab*_ddpg_seed*.txt"))]
n0 = lambda c, t, w: c[t]["policies"][w]["success_N0"]
last = ("latest-000151", "latest-000152")
pairs = [(n0(c, t, "live"), n0(c, t, "target")) for c in runs for t in last]
mean = lambda xs: sum(xs) / len(xs)
swing = lambda w: mean([abs(n0(c, last[0], w) - n0(c, last[1], w)) for c in runs])
print(json.dumps({"runs": len(runs), "best_N0": [round(mean([n0(c, "best", w) for c in runs]), 3) for w in ("live", "target")],
                  "last_N0": [round(mean([p[0] for p in pairs]), 3), round(mean([p[1] for p in pairs]), 3)],
                  "target_higher_lower_equal": [sum(b > a for a, b in pairs), sum(b < a for a, b in pairs),
                                                sum(abs(b - a) < 1e-6 for a, b in pairs)],
                  "swing_151_152": [round(swing("live"), 3), round(swing("target"), 3)]}))
