"""48 DOF of the 2026-12-24 campaign: seeds 1-3 from the H100 run (layer 1's held-out curve; layer 2 lost with the
machine), seeds 0 and 4 rerun whole on an H200 (layer 1 bit for bit the H100's: same validation history)."""
import csv, json, sys
D = sys.argv[1]
curves = {}
for s in (1, 2, 3):
    m = json.load(open(f"{D}/n8_h100_seeds123_layer1/seed{s}/metrics.json"))
    curves[s] = {"points": [[p["env_steps"], p["success_rate"]] for p in m["curve"]], "source": "H100, layer 1 only",
                 "kept_iteration": m["selected_iteration"], "final": None}
for row in csv.DictReader(open(f"{D}/n8_h200_seeds04/curves.csv")):
    s = int(row["seed"])
    c = curves.setdefault(s, {"points": [], "source": "H200, whole run", "final": None})
    c["points"].append([int(row["env_steps"]), float(row["success_rate"])])
for s in (0, 4):
    m = json.load(open(f"{D}/n8_h200_seeds04/reuse_l1_150/seed{s}/global/metrics.json"))
    curves[s]["final"] = m["success_rate"]
    curves[s]["kept_iteration"] = json.load(open(f"{D}/n8_h200_seeds04/reuse_l1_150/seed{s}/local/metrics.json"))["selected_iteration"]
out = {"dof": 48, "folds": 8, "budget": 6000000, "target": 0.9, "eval_episodes": 500, "note": __doc__,
       "per_seed": {}}
for s in sorted(curves):
    c = curves[s]
    hit = next((e for e, r in c["points"] if r >= 0.9), None)
    out["per_seed"][str(s)] = {**c, "steps_to_90": hit, "last_evaluated_steps": c["points"][-1][0]}
json.dump(out, open(f"{D}/n8_combined.json", "w"), indent=1)
for s, v in out["per_seed"].items():
    print(s, v["source"], v["kept_iteration"], v["steps_to_90"], v["final"], v["points"][-1])
