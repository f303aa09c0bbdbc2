"""The search's rows: for each finished run under runs/ (in the search's folder), the seen winds'
recovery, action difference at +10, settled and stationary settled, the changing return, the
wall seconds, and on the full gridworld the unseen winds' settled action difference.

    python summarize.py
"""

import json
from pathlib import Path

for path in sorted(Path("runs").glob("*/s*/gridworld*-escp-*/eval.json")):
    record = json.loads(path.read_text())
    results = record["results"]
    changing = results["changing"]["action_diff"]
    seen, stationary = changing["seen"], results["stationary"]["action_diff"]["seen"]
    candidate, seed, run = path.parts[1], path.parts[2], path.parts[3]
    world = run.rsplit("-escp-", 1)[0]
    unseen = changing.get("unseen")
    print(
        f"{world:18s} {candidate:13s} {seed}  recovery {seen['recovery_steps']!s:>5s}"
        f"  at+10 {seen['at_10']:.3f}  settled {seen['settled']:.3f}"
        f"  stationary {stationary['settled']:.3f}"
        f"  return {results['changing']['return_mean']:.1f}  wall {record['wall_seconds']:.0f}"
        + (f"  unseen settled {unseen['settled']:.3f}" if unseen else "")
    )
