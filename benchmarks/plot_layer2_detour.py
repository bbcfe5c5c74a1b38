"""docs/reuse_ik/layer2_detour.png: validation success of layer 2 against its env steps on 2 folds (docs §27).

    python benchmarks/plot_layer2_detour.py      (reads docs/reuse_ik/layer2_detour.json)
"""
import json

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

d = json.load(open("docs/reuse_ik/layer2_detour.json"))
fig, ax = plt.subplots(figsize=(8, 4.2))
old = d["default_layer2_seed0"]["validation_by_env_steps"]
ax.plot([int(s) / 1e6 for s in old], [100 * v for v in old.values()], "o-", color="gray",
        label="layer 2 as default (theta on the last fold, every control step), seed 0")
per_it = 1024 * 4 * 50
for name, c in (("g2_d50_t150_std03", "C0"), ("g2_d50_t150_std03_s1", "C1"), ("g2_d50_t150_std03_s2", "C2")):
    r = d["runs"][name]
    its = sorted(int(i) for i in r["validation_by_iteration"])
    ax.plot([i * per_it / 1e6 for i in its], [100 * r["validation_by_iteration"][str(i)] for i in its], "o-", color=c,
            label=f"detour theta (both folds, 1 s holds, first 3 s), seed {r['seed']}; held-out {100 * r['held_out_success_rate']:.1f} %")
ax.axhline(100 * d["theta_zero_validation"], color="k", ls=":", label="theta = 0 (validation 97.3 %; held-out 97.6 %)")
ax.set_xlabel("layer-2 env control steps [M]")
ax.set_ylabel("validation success, 1000 goals [%]")
ax.set_title("2 folds over the pipeline's seed-0 fold: layer 2 that can detour (CPU, servo snake, 4 s episodes)", fontsize=9)
ax.set_ylim(95.5, 100)
ax.grid(alpha=0.3)
ax.legend(fontsize=7, loc="lower right")
fig.tight_layout()
fig.savefig("docs/reuse_ik/layer2_detour.png", dpi=110)
