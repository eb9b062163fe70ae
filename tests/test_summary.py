"""summarize / iqm / stratified_bootstrap against plain reference computations."""

import numpy as np
import pytest
import xarray as xr
from scipy.stats import trim_mean

import jaxqnav as jq
from jaxqnav.summary import iqm, stratified_bootstrap


def _reference_bootstrap(scores, statistic, reps, confidence, seed):
    """The algorithm written as loops: scores [runs, strata] of one configuration."""
    runs, strata = scores.shape
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, runs, size=(reps, strata, runs))
    stats = []
    for r in range(reps):
        pooled = []
        for j in range(strata):
            for i in range(runs):
                pooled.append(scores[idx[r, j, i], j])
        pooled = np.sort(np.array(pooled))
        if statistic == "iqm":
            cut = int(0.25 * len(pooled))
            pooled = pooled[cut:len(pooled) - cut]
        stats.append(pooled.mean())
    tail = (1 - confidence) / 2 * 100
    return np.percentile(stats, [tail, 100 - tail])


def test_iqm_equals_scipy_trim_mean():
    stats = pytest.importorskip("scipy.stats")
    rng = np.random.default_rng(1)
    for n in (1, 2, 3, 4, 5, 7, 8, 100, 101):
        x = rng.normal(size=(3, n))
        np.testing.assert_allclose(iqm(x, axis=-1), stats.trim_mean(x, 0.25, axis=-1), rtol=1e-12)


@pytest.mark.parametrize("statistic", ["mean", "iqm"])
@pytest.mark.parametrize("strata", [1, 3])
def test_bootstrap_matches_reference_loop(statistic, strata):
    rng = np.random.default_rng(2)
    scores = rng.exponential(size=(2, 9, strata))
    est, low, high = stratified_bootstrap(scores, statistic, reps=300, confidence=0.9, seed=7)
    for c in range(2):
        ref_low, ref_high = _reference_bootstrap(scores[c], statistic, 300, 0.9, 7)
        np.testing.assert_allclose([low[c], high[c]], [ref_low, ref_high], rtol=1e-12)
        flat = scores[c].reshape(-1)
        expected = flat.mean() if statistic == "mean" else iqm(flat)
        np.testing.assert_allclose(est[c], expected, rtol=1e-12)
        assert low[c] < high[c]
        if statistic == "mean":
            # the sample mean is the mean of the bootstrap means, so it lies
            # inside their central interval (no such guarantee for the IQM)
            assert low[c] <= est[c] <= high[c]


@pytest.mark.parametrize("statistic", ["mean", "iqm"])
def test_unstratified_bootstrap_equals_scipy(statistic):
    """With one stratum the stratified bootstrap is scipy.stats.bootstrap's
    percentile method: the same resampling draws from the same generator
    (rng.integers(0, n, (reps, n))) and the same linear-interpolation
    quantiles, hence the same interval."""
    from scipy import stats as sps

    gen = np.random.default_rng(5)
    scores = gen.exponential(size=(1, 37, 1))
    _, low, high = stratified_bootstrap(scores, statistic, reps=999, confidence=0.9, seed=11)
    fn = np.mean if statistic == "mean" else (lambda x, axis: sps.trim_mean(x, 0.25, axis=axis))
    ref = sps.bootstrap((scores[0, :, 0],), fn, n_resamples=999, confidence_level=0.9, method="percentile",
                        rng=np.random.default_rng(11), vectorized=True)
    np.testing.assert_allclose([low[0], high[0]], [ref.confidence_interval.low, ref.confidence_interval.high],
                               rtol=1e-12)


def test_stratified_resampling_keeps_strata_apart():
    # Two strata with constant but different scores: resampling within each
    # stratum can never change the pooled mean, so the interval is a point.
    scores = np.stack([np.zeros(10), np.ones(10)], axis=-1)[None]
    est, low, high = stratified_bootstrap(scores, "mean", reps=200)
    assert est[0] == low[0] == high[0] == 0.5


def test_interval_width_matches_normal_theory():
    rng = np.random.default_rng(3)
    x = rng.normal(size=(1, 400, 1))
    _, low, high = stratified_bootstrap(x, "mean", reps=4000, seed=1)
    expected = 2 * 1.96 * x.std() / np.sqrt(400)
    assert abs((high - low)[0] - expected) / expected < 0.1


def _toy_sweep():
    rng = np.random.default_rng(4)
    success = rng.random((2, 3, 20, 10)) < np.array([0.2, 0.8])[:, None, None, None]
    return xr.Dataset({"success": (("alpha", "gamma", "seed", "episode"), success)},
                      coords={"alpha": [0.1, 0.5], "gamma": [0.9, 0.95, 0.99]})


def test_summarize_dataset():
    ds = _toy_sweep()
    s = jq.summarize(ds, window=5, reps=500)
    assert s["mean"].dims == ("alpha", "gamma")
    scores = ds["success"].isel(episode=slice(5, 10)).mean("episode")
    np.testing.assert_allclose(s["mean"].values, scores.mean("seed").values)
    np.testing.assert_allclose(s["iqm"].values, trim_mean(scores.values, 0.25, axis=-1))
    assert (s["mean_low"] <= s["mean"]).all() and (s["mean"] <= s["mean_high"]).all()
    assert float(s["mean"].sel(alpha=0.5).min()) > float(s["mean"].sel(alpha=0.1).max())
    assert int(s["num_runs"]) == 20
    pooled = jq.summarize(ds, strata=["gamma"], reps=500)
    assert pooled["mean"].dims == ("alpha",) and int(pooled["num_runs"]) == 60


def test_summarize_a_real_sweep(teleport):
    env, params = teleport
    ds = jq.sweep(env, params, {"alpha": [0.1, 0.5]}, num_seeds=8, num_episodes=20, workers=0)
    s = jq.summarize(ds, metric="length", reps=200)
    # by hand in NumPy: each run's mean over the default window (the last tenth: episodes 18 and 19),
    # then the mean and the interquartile mean (scipy's 25 % trimmed mean) over the 8 seeds
    length = ds["length"].transpose("alpha", "seed", "episode").values.astype(np.float64)
    assert length.shape == (2, 8, 20)
    per_run = (length[:, :, 18] + length[:, :, 19]) / 2
    np.testing.assert_allclose(s["mean"].transpose("alpha").values, per_run.mean(axis=1))
    np.testing.assert_allclose(s["iqm"].transpose("alpha").values, trim_mean(per_run, 0.25, axis=1))
    assert int(s["num_runs"]) == 8


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(metric="reward"), "metric: 'reward' is not a variable"),
        (dict(window=0), r"window: must be an integer in \[1, 10\]"),
        (dict(window=11), "window"),
        (dict(strata=["seed"]), "strata: 'seed' is not a configuration dim"),
        (dict(strata=["beta"]), "strata: 'beta'"),
        (dict(statistics=["median"]), "unknown statistic 'median'"),
        (dict(confidence=1.0), r"confidence: must be in \(0, 1\)"),
        (dict(reps=0), "reps: must be an integer >= 1"),
    ],
)
def test_summarize_bad_input(kwargs, message):
    with pytest.raises(ValueError, match=message):
        jq.summarize(_toy_sweep(), **kwargs)


def test_summarize_needs_seed_dim():
    with pytest.raises(ValueError, match="'seed' dim"):
        jq.summarize(_toy_sweep().isel(seed=0))
