"""An independent float64 implementation of lp3's networks and optimizer, the oracle of the
network and Adam checks of lp3-train/tests/numpy_oracle.rs. It reads one JSON object on stdin
({"policy": ..., "critic": ..., "adam": ...}) and prints, for each part, the values below.
Gradients come from central finite differences of the networks' outputs (mpo.py's `fd`), not
from derived formulas.

Semantics (Acme's networks, lp3's learner::networks; lp3's learner::adam):
* Parameters, flat and in lp3's order: the first linear layer's weights [input, width] (row
  major) and biases, the layer norm's gamma and beta, each further layer's weights and biases,
  then the head's weights and biases.
* Torso: h = tanh(LayerNorm(x W0 + b0) * gamma + beta), LayerNorm over each row with the
  biased variance and eps 1e-5; then h = ELU(h W + b) (alpha 1) for each further layer.
* Policy: the head's 2A outputs are the means, then raw scales;
  std = softplus(raw) * init_scale / ln 2 + 1e-6. Gradients: of
  L = sum d_mean * mean + sum d_std * std in every parameter.
* Critic: the head's K Z outputs are logits; probabilities = softmax over each objective's Z
  atoms, expected Q_k = sum_z p_kz atoms_kz. Gradients: of L = sum d_logits * logits.
* Adam (beta1 0.9, beta2 0.999), as textbook: each parameter's gradient g is first scaled by
  min(1, max_norm / |g|_2); m = beta1 m + (1 - beta1) g, v = beta2 v + (1 - beta2) g^2,
  p -= lr m_hat / (sqrt(v_hat) + eps) with m_hat = m / (1 - beta1^t), v_hat = v / (1 - beta2^t).

Outputs: the policy's "mean", "std" and "grads" (one list per parameter); the critic's "logits",
"probabilities", "expected_q" and "grads"; for each Adam step, the "clipped" gradients and how
far each parameter has "moved" from its start.
"""

import json
import sys

import numpy as np

from mpo import fd, softplus


def torso(params, x, widths):
    """The torso's output for input rows x, `widths` = [input, hidden...]."""
    w0 = params[0].reshape(widths[0], widths[1])
    z = x @ w0 + params[1]
    mean = z.mean(axis=1, keepdims=True)
    var = ((z - mean) ** 2).mean(axis=1, keepdims=True)
    h = np.tanh((z - mean) / np.sqrt(var + 1e-5) * params[2] + params[3])
    for i, (w_in, w_out) in enumerate(zip(widths[1:], widths[2:])):
        z = h @ params[4 + 2 * i].reshape(w_in, w_out) + params[5 + 2 * i]
        h = np.where(z > 0, z, np.expm1(np.minimum(z, 0.0)))
    return h


def network(params, x, widths, outputs):
    """The head's outputs [rows, outputs]."""
    h = torso(params, x, widths)
    return h @ params[-2].reshape(widths[-1], outputs) + params[-1]


def gradients(loss, params):
    """The finite-difference gradient of loss(params) in each parameter, as lists."""
    grads = []
    for j, p in enumerate(params):

        def only(v, j=j):
            return loss(params[:j] + [v] + params[j + 1 :])

        grads.append(fd(only, p).tolist())
    return grads


def policy(c):
    params = [np.array(p, dtype=np.float64) for p in c["params"]]
    x = np.array(c["x"])
    widths, a = [x.shape[1]] + c["hidden"], c["action_dim"]
    unit = c["init_scale"] / np.log(2.0)

    def gaussian(ps):
        out = network(ps, x, widths, 2 * a)
        return out[:, :a], softplus(out[:, a:]) * unit + 1e-6

    d_mean, d_std = np.array(c["d_mean"]), np.array(c["d_std"])

    def loss(ps):
        mean, std = gaussian(ps)
        return np.sum(d_mean * mean) + np.sum(d_std * std)

    mean, std = gaussian(params)
    return {"mean": mean.tolist(), "std": std.tolist(), "grads": gradients(loss, params)}


def critic(c):
    params = [np.array(p, dtype=np.float64) for p in c["params"]]
    x = np.array(c["x"])
    atoms = np.array(c["atoms"])  # [K, Z]
    widths, (k, z) = [x.shape[1]] + c["hidden"], atoms.shape
    d_logits = np.array(c["d_logits"])

    def logits(ps):
        return network(ps, x, widths, k * z)

    out = logits(params).reshape(-1, k, z)
    e = np.exp(out - out.max(axis=2, keepdims=True))
    probs = e / e.sum(axis=2, keepdims=True)
    return {
        "logits": out.reshape(-1, k * z).tolist(),
        "probabilities": probs.tolist(),
        "expected_q": (probs * atoms[None]).sum(axis=2).tolist(),
        "grads": gradients(lambda ps: np.sum(d_logits * logits(ps)), params),
    }


def adam(c):
    beta1, beta2 = 0.9, 0.999
    params = [np.array(p, dtype=np.float64) for p in c["params"]]
    start = [p.copy() for p in params]
    m = [np.zeros_like(p) for p in params]
    v = [np.zeros_like(p) for p in params]
    lr, eps, max_norm = c["lr"], c["epsilon"], c["max_norm"]
    steps = []
    for t, grads in enumerate(c["grads"], start=1):
        clipped = []
        for i, g in enumerate(grads):
            g = np.array(g, dtype=np.float64)
            norm = np.linalg.norm(g)
            if norm > max_norm:
                g = g * (max_norm / norm)
            clipped.append(g.tolist())
            m[i] = beta1 * m[i] + (1 - beta1) * g
            v[i] = beta2 * v[i] + (1 - beta2) * g**2
            m_hat = m[i] / (1 - beta1**t)
            v_hat = v[i] / (1 - beta2**t)
            params[i] = params[i] - lr * m_hat / (np.sqrt(v_hat) + eps)
        steps.append({"clipped": clipped, "moved": [(p - s).tolist() for p, s in zip(params, start)]})
    return steps


request = json.load(sys.stdin)
parts = {"policy": policy, "critic": critic, "adam": adam}
print(json.dumps({part: check(request[part]) for part, check in parts.items()}))
