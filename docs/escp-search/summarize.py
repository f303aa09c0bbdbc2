"""The budget candidate's rows: seen winds of each finished run (recovery, at +10, settled,
stationary settled, changing return, wall seconds)."""
import glob, json
for path in sorted(glob.glob("runs/*/s*/gridworld*-escp-*/eval.json")):
    d = json.load(open(path)); r = d["results"]
    c = r["changing"]["action_diff"]["seen"]; s = r["stationary"]["action_diff"]["seen"]
    world = path.split("/")[3].rsplit("-escp-", 1)[0]
    print(f"{world:18s} {path.split('/')[1]:13s} s{path.split('/')[2][1]}  recovery {str(c['recovery_steps']):>5s}  at+10 {c['at_10']:.3f}"
          f"  settled {c['settled']:.3f}  stationary {s['settled']:.3f}  return {r['changing']['return_mean']:.1f}  wall {d['wall_seconds']:.0f}"
          + (f"  unseen settled {r['changing']['action_diff']['unseen']['settled']:.3f}"
             if r["changing"]["action_diff"].get("unseen") else ""))
