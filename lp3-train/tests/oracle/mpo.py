"""An independent float64 implementation of lp3's learning losses, the oracle of the loss
checks of lp3-train/tests/numpy_oracle.rs. It reads cases as JSON on stdin and prints, for each,
the loss values and their gradients: the E-step's weights, the temperature dual and its gradient
in the raw temperatures, the M-step's policy loss, the mean's KL, the gradients in the online
means and standard deviations and in the raw trust-region multipliers (MO-MPO and LS), the
categorical projection, the critic's cross-entropy and its gradient in the logits. Gradients
come from central finite differences (`fd`) of the losses as their stop-gradients define them
(the E-step's weights, the trust-region multipliers in the policy's term and the KL in the
multipliers' term are constants), not from derived formulas. The networks and Adam have their
own oracle, networks.py, which imports `fd` and `softplus` from here.

Semantics (Acme's MPO and MO-MPO, lp3's docs/algorithms.md sections 2 and 3):
* E-step: per state and E-step objective, weights softmax_i(Q_i / eta) over the N samples,
  eta = softplus(raw) + 1e-8 taken from the temperature table column of the state's
  preference; the dual L_eta = mean_b sum_k eta (eps + logsumexp_i(Q_i / eta) - ln N). LS:
  one objective, Q = sum_k w_k Q_k, bound = the scalarized bound.
* M-step: L_pi = -mean_b sum_i W_i [log N(a; mu, sd_t) + log N(a; mu_t, sd)] (no 2 pi term),
  KL_mu_d = mean_b KL(N(mu_t, sd_t) || N(mu, sd_t)), KL_sd_d likewise with (mu_t, sd),
  L_trust = sum_d alpha_mu_d KL_mu_d + alpha_sd_d KL_sd_d (alpha constant)
          + sum_d alpha_d (bound - KL_d) (KL constant), bounds eps_mean / A and eps_stddev.
* Categorical projection: the L2 projection of r + gamma z onto the support.
* Critic loss: -mean over distributions of sum_z target_z log softmax(logits)_z.
"""

import json
import sys

import numpy as np


def softplus(x):
    return np.logaddexp(0.0, x)


def positive(raw):
    return softplus(raw) + 1e-8


def fd(f, x, h=1e-6):
    """Central differences of the scalar f at every element of x."""
    x = np.array(x, dtype=np.float64)
    g = np.zeros_like(x)
    for i in np.ndindex(x.shape):
        step = h * max(1.0, abs(x[i]))
        up, down = x.copy(), x.copy()
        up[i] += step
        down[i] -= step
        g[i] = (f(up) - f(down)) / (2 * step)
    return g


def e_step_q(c):
    q = np.array(c["q"])  # [N, B, K]
    pref = np.array(c["preference"])  # [B, K]
    if c["scalarized"] is not None:
        return (q * pref[None]).sum(axis=2, keepdims=True), np.full((q.shape[1], 1), c["scalarized"])
    return q, pref


def temperature_of(raw, columns):
    """eta [B, Kt] from the raw table [Kt, J] and each state's column."""
    kt = raw.shape[0]
    return np.array([[positive(raw[k, columns[b][k]]) for k in range(kt)] for b in range(len(columns))])


def temperature_loss(raw, q, bounds, columns):
    eta = temperature_of(raw, columns)
    n = q.shape[0]
    scaled = q / eta[None]
    lse = np.log(np.exp(scaled - scaled.max(axis=0)).sum(axis=0)) + scaled.max(axis=0)
    return np.mean(np.sum(eta * (bounds + lse - np.log(n)), axis=1))


def weights(raw, q, columns):
    eta = temperature_of(raw, columns)
    scaled = q / eta[None]
    w = np.exp(scaled - scaled.max(axis=0))
    return (w / w.sum(axis=0)).sum(axis=2)  # [N, B]


def gaussian_kl(mu1, sd1, mu2, sd2):
    return np.log(sd2 / sd1) + (sd1**2 + (mu1 - mu2) ** 2) / (2 * sd2**2) - 0.5


def log_lik(x, mu, sd):
    return (-0.5 * ((x - mu) / sd) ** 2 - np.log(sd)).sum(axis=2)


def case(c):
    q, bounds = e_step_q(c)
    cols = c["columns"]
    raw_t = np.array(c["raw_temperature"])
    w = weights(raw_t, q, cols)
    x = np.array(c["samples"])
    mu_t, sd_t = np.array(c["target_mean"]), np.array(c["target_std"])
    mu0, sd0 = np.array(c["online_mean"]), np.array(c["online_std"])
    am0, as0 = positive(np.array(c["raw_alpha_mean"])), positive(np.array(c["raw_alpha_std"]))
    a = mu0.shape[1]
    kl_mu = lambda mu: gaussian_kl(mu_t, sd_t, mu, sd_t).mean(axis=0)
    kl_sd = lambda sd: gaussian_kl(mu_t, sd_t, mu_t, sd).mean(axis=0)

    def policy_loss(mu, sd):
        return -np.mean(np.sum(w * (log_lik(x, mu[None], sd_t[None]) + log_lik(x, mu_t[None], sd[None])), axis=0))

    def policy_part(mu, sd):
        return policy_loss(mu, sd) + np.sum(am0 * kl_mu(mu)) + np.sum(as0 * kl_sd(sd))

    em, es = c["epsilon_mean"] / a, c["epsilon_stddev"]
    out = {
        "weights": w.tolist(),
        "temperature_loss": float(temperature_loss(raw_t, q, bounds, cols)),
        "policy_loss": float(policy_loss(mu0, sd0)),
        "kl_mean": float(kl_mu(mu0).mean()),
        "d_mean": fd(lambda m: policy_part(m, sd0), mu0).tolist(),
        "d_std": fd(lambda s: policy_part(mu0, s), sd0).tolist(),
        "d_temperature": fd(lambda r: temperature_loss(r, q, bounds, cols), raw_t).tolist(),
        "d_alpha_mean": fd(lambda r: np.sum(positive(r) * (em - kl_mu(mu0))), np.array(c["raw_alpha_mean"])).tolist(),
        "d_alpha_std": fd(lambda r: np.sum(positive(r) * (es - kl_sd(sd0))), np.array(c["raw_alpha_std"])).tolist(),
    }
    p = c["projection"]
    atoms = np.linspace(p["vmin"], p["vmax"], len(p["probs"]))
    dz = atoms[1] - atoms[0]
    tz = np.clip(p["reward"] + p["discount"] * atoms, p["vmin"], p["vmax"])
    # Each shifted atom's mass goes to the support points within dz, by closeness.
    proj = (np.clip(1 - np.abs(tz[None, :] - atoms[:, None]) / dz, 0, 1) * np.array(p["probs"])[None]).sum(axis=1)
    out["projected"] = proj.tolist()
    logits, targets, z = np.array(c["logits"]), np.array(c["targets"]), c["atoms"]

    def ce(l):
        l = l.reshape(-1, z)
        lse = np.log(np.exp(l - l.max(axis=1, keepdims=True)).sum(axis=1)) + l.max(axis=1)
        return -np.mean(np.sum(targets.reshape(-1, z) * (l - lse[:, None]), axis=1))

    out["ce_loss"] = float(ce(logits))
    out["ce_grad"] = fd(ce, logits).tolist()
    return out


if __name__ == "__main__":
    cases = json.load(sys.stdin)
    print(json.dumps([case(c) for c in cases]))
