"""Draws the training returns of the in-process and the distributed cartpole-swingup runs in
one figure (docs/plots/cartpole-distributed.png). Run from the repository root with any Python
that has matplotlib, e.g. target/deps/venv/bin/python docs/runs/cartpole-distributed/compare.py"""
import csv
import json
import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt

HERE = "docs/runs/cartpole-distributed"
RUNS = [
    ("threads", "2 actor threads, seed 0"),
    ("remote", "2 `lp3 actor` processes through Redis, seed 0"),
    ("threads1", "2 actor threads, seed 1"),
    ("remote1", "2 `lp3 actor` processes through Redis, seed 1"),
]
STYLE = {"threads": ("C0", "-"), "remote": ("C1", "-"), "threads1": ("C0", "--"), "remote1": ("C1", "--")}

fig, ax = plt.subplots(figsize=(7, 4))
for name, label in RUNS:
    with open(f"{HERE}/{name}/metrics.csv") as f:
        rows = [r for r in csv.DictReader(f) if r["return/task"] not in ("", "nan")]
    final = json.load(open(f"{HERE}/{name}/summary.json"))["evaluation"]["policies"][0]["returns"]["task"]
    x = [int(r["env_steps"]) for r in rows]
    y = [float(r["return/task"]) for r in rows]
    color, line = STYLE[name]
    ax.plot(x, y, color=color, linestyle=line, label=f"{label} (final evaluation {final:.1f})")
ax.set_xlabel("environment steps")
ax.set_ylabel("training return (exploring policy)")
ax.set_title("cartpole-swingup, MPO, 128 samples per insert")
ax.legend(loc="lower right", fontsize=8)
ax.grid(alpha=0.3)
fig.tight_layout()
fig.savefig("docs/plots/cartpole-distributed.png", dpi=110)
