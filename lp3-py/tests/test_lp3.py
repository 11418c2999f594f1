"""The Python package against lp3-runtime: bit-identical actions on golden cases, errors as
exceptions. Run by `cargo xtask test` (tests/tests/python_package.rs writes the model files
into $LP3_TEST_MODELS and runs pytest on this file in the test venv)."""

import os
import pathlib

import numpy as np
import pytest

import lp3

MODELS = os.environ.get("LP3_TEST_MODELS")
if not MODELS:
    raise RuntimeError(
        "LP3_TEST_MODELS is not set: run these tests with `cargo test -p lp3-tests --test python_package`"
    )
MODELS = pathlib.Path(MODELS)
POLICIES = sorted(MODELS.glob("*.lp3"))


def bits(x):
    return np.ascontiguousarray(x, dtype=np.float32).view(np.uint32)


def test_the_model_files_are_there():
    names = {p.stem for p in POLICIES}
    assert {"tiny", "cartpole", "humanoid", "cartpole-swingup-mpo"} <= names


@pytest.mark.parametrize("path", POLICIES, ids=lambda p: p.stem)
def test_batched_actions_are_bit_identical_to_the_runtime(path):
    p = lp3.Policy.load(str(path))
    g = p.golden_cases()
    assert g["obs"].shape[0] > 0
    assert p.self_test() == g["obs"].shape[0]
    actions = p.act(g["obs"], eps=g["eps"])
    assert actions.shape == g["action"].shape and actions.dtype == np.float32
    np.testing.assert_array_equal(bits(actions), bits(g["action"]))


@pytest.mark.parametrize("path", POLICIES, ids=lambda p: p.stem)
def test_single_actions_are_bit_identical_to_the_runtime(path):
    p = lp3.Policy.load(str(path))
    g = p.golden_cases()
    for obs, eps, want in zip(g["obs"], g["eps"], g["action"]):
        got = p.act(obs, eps=eps)
        assert got.shape == (p.action_dim,)
        np.testing.assert_array_equal(bits(got), bits(want))
        # float64 observations and lists convert to the same float32 values
        np.testing.assert_array_equal(bits(p.act(obs.astype(np.float64).tolist(), eps=eps.tolist())), bits(want))


def test_percentiles_select_support_points_and_shared_eps_broadcasts():
    p = lp3.Policy.load(str(MODELS / "tiny.lp3"))
    dists = p.preference_distribution()
    assert dists and set(dists[0]) == {"objective", "support", "probabilities"}
    assert abs(sum(dists[0]["probabilities"]) - 1.0) < 1e-5
    # The reference files carry no certification record (a trained run's is tested in
    # lp3-train/tests/uncertified_dial.rs).
    assert p.certified is False and p.certification() == {"status": "not_checked", "certified": False}
    assert p.inspect()["certification"]["status"] == "not_checked"
    for q in (0.05, 0.5, 0.95):
        eps = p.preference(q)
        k = p.objectives.index(dists[0]["objective"])
        assert float(eps[k]) in [np.float32(s) for s in dists[0]["support"]]
        obs = p.golden_cases()["obs"][:4]
        np.testing.assert_array_equal(bits(p.act(obs, percentile=q)), bits(p.act(obs, eps=eps)))
    by_name = p.act(np.zeros(p.observation_dim), percentile={dists[0]["objective"]: 0.9})
    np.testing.assert_array_equal(bits(by_name), bits(p.act(np.zeros(p.observation_dim), eps=p.preference(0.9))))
    mean, std = p.gaussian(np.zeros((3, p.observation_dim)))
    assert mean.shape == std.shape == (3, p.action_dim) and (std > 0).all()


def test_inspect_describes_the_file():
    p = lp3.Policy.load(str(MODELS / "cartpole-swingup-mpo.lp3"))
    info = p.inspect()
    assert info["task"].startswith("cartpole-swingup")
    assert info["observation_dim"] == 5 and info["action_dim"] == 1
    assert info["self_test_passed"] is True
    assert info["layers"][0] == "linear 5->64"
    assert "cartpole-swingup" in repr(p)


@pytest.mark.parametrize("name", ["truncated", "flipped", "not-lp3"])
def test_hostile_files_raise(name):
    with pytest.raises(lp3.Lp3Error):
        lp3.Policy.load(str(MODELS / "hostile" / f"{name}.bin"))
    with pytest.raises(lp3.Lp3Error):
        lp3.Policy.from_bytes((MODELS / "hostile" / f"{name}.bin").read_bytes())


def test_bad_inputs_raise_with_lp3s_message():
    p = lp3.Policy.load(str(MODELS / "tiny.lp3"))
    o, k = p.observation_dim, len(p.objectives)
    with pytest.raises(lp3.Lp3Error, match="values per row"):
        p.act(np.zeros(o + 1))
    with pytest.raises(lp3.Lp3Error, match="not finite"):
        p.act(np.full(o, np.nan))
    with pytest.raises(lp3.Lp3Error, match="1 or 2 dimensions"):
        p.act(np.zeros((1, 1, o)))
    with pytest.raises(lp3.Lp3Error, match="not both"):
        p.act(np.zeros(o), percentile=0.5, eps=p.preference())
    with pytest.raises(lp3.Lp3Error):
        p.act(np.zeros(o), percentile=1.5)
    with pytest.raises(lp3.Lp3Error, match="rows for"):
        p.act(np.zeros((3, o)), eps=np.tile(p.preference(), (2, 1)))
    with pytest.raises(lp3.Lp3Error):
        p.act(np.zeros(o), eps=np.full(k, -1.0))
    with pytest.raises(lp3.Lp3Error, match="not convertible"):
        p.act("not numbers")
    with pytest.raises(FileNotFoundError):
        lp3.Policy.load(str(MODELS / "missing.lp3"))


def test_the_gymnasium_example_balances_the_pole():
    """docs/training.md's gymnasium loop: the trained policy in dm_control's cartpole-swingup."""
    import subprocess
    import sys

    example = pathlib.Path(__file__).parent.parent / "examples" / "gymnasium_cartpole.py"
    out = subprocess.run(
        [sys.executable, str(example), str(MODELS / "cartpole-swingup-mpo.lp3")],
        env={**os.environ, "MUJOCO_GL": "disable"},
        capture_output=True,
        text=True,
        check=True,
    )
    ret = float(out.stdout.split()[-1])
    assert ret > 800, out.stdout
