"""The budget candidate's rows: seen winds of each finished run (recovery, at +10, settled,
stationary settled, changing return, wall seconds)."""
import glob, json
for path in sorted(glob.glob("runs/*/s*/gridworld-diagonal-escp-*/eval.json")):
    d = json.load(open(path)); r = d["results"]
    c = r["changing"]["action_diff"]["seen"]; s = r["stationary"]["action_diff"]["seen"]
    print(f"{path.split('/')[1]:11s} s{path.split('/')[2][1]}  recovery {str(c['recovery_steps']):>5s}  at+10 {c['at_10']:.3f}"
          f"  settled {c['settled']:.3f}  stationary {s['settled']:.3f}  return {r['changing']['return_mean']:.1f}  wall {d['wall_seconds']:.0f}")
