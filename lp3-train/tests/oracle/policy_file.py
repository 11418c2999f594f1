"""An independent float64 evaluation of an lp3 model file's policy, the oracle of the golden
cases an export stores (lp3-train/tests/oracle/golden.rs). It reads one JSON object on stdin:
{"files": [{"name", "observation": {"offset", "scale"}, "preference_inputs": [{"objective",
"encoding", "offset", "scale"}], "layers": [...], "action": {"low", "high", "clip"},
"action_dim", "cases": [{"obs", "eps", "action"}]}]}, and prints {"files": [{"name", "cases",
"interior", "max_abs_diff"}]}: for each file, how far the golden cases' actions lie from this
evaluation, and how many of them lie strictly inside the action bounds (a clamped one agrees
whatever the network computed).

Semantics (lp3-model-format/FORMAT.md, "Evaluation"), computed here in float64 with numpy:
* input = ((obs - offset) * scale, then for each preference input (g(eps[objective]) - offset)
  * scale with g the identity or the natural log);
* layers in order: linear y = b + x W (W input-major), layer norm over the whole vector (biased
  variance, epsilon inside the root) then scale and offset, tanh, ELU (alpha 1), ReLU;
* the action: the first action_dim outputs; "tanh_rescale" maps m to
  low + (tanh(m) + 1) / 2 (high - low); then clamped to [low, high].
"""

import json
import sys

import numpy as np


def forward(f, obs, eps):
    obs = np.asarray(obs, dtype=np.float64)
    ob = f["observation"]
    x = list((obs - np.asarray(ob["offset"])) * np.asarray(ob["scale"]))
    for p in f["preference_inputs"]:
        e = float(eps[p["objective"]])
        g = np.log(e) if p["encoding"] == "log" else e
        x.append((g - p["offset"]) * p["scale"])
    x = np.asarray(x, dtype=np.float64)
    for layer in f["layers"]:
        kind = layer["kind"]
        if kind == "linear":
            w = np.asarray(layer["weights"], dtype=np.float64).reshape(layer["input"], layer["output"])
            x = np.asarray(layer["bias"], dtype=np.float64) + x @ w
        elif kind == "layer_norm":
            mean = x.mean()
            var = ((x - mean) ** 2).mean()
            x = (x - mean) / np.sqrt(var + layer["epsilon"]) * np.asarray(layer["scale"]) + np.asarray(
                layer["offset"]
            )
        elif kind == "tanh":
            x = np.tanh(x)
        elif kind == "elu":
            x = np.where(x > 0, x, np.expm1(np.minimum(x, 0.0)))
        elif kind == "relu":
            x = np.maximum(x, 0.0)
        else:
            raise ValueError(f"unknown layer {kind}")
    m = x[: f["action_dim"]]
    low = np.asarray(f["action"]["low"], dtype=np.float64)
    high = np.asarray(f["action"]["high"], dtype=np.float64)
    if f["action"]["clip"] == "tanh_rescale":
        m = low + (np.tanh(m) + 1.0) * 0.5 * (high - low)
    return np.clip(m, low, high)


def main():
    request = json.load(sys.stdin)
    answers = []
    for f in request["files"]:
        worst, interior = 0.0, 0
        low, high = np.asarray(f["action"]["low"]), np.asarray(f["action"]["high"])
        for case in f["cases"]:
            ours = forward(f, case["obs"], case["eps"])
            worst = max(worst, float(np.max(np.abs(ours - np.asarray(case["action"], dtype=np.float64)))))
            # A clamped action agrees whatever the network computed: count those that are not.
            interior += int(np.all((ours > low) & (ours < high)))
        answers.append({"name": f["name"], "cases": len(f["cases"]), "interior": interior, "max_abs_diff": worst})
    json.dump({"files": answers}, sys.stdout)


if __name__ == "__main__":
    main()
