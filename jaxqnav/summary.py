"""Per-configuration summaries of a sweep: mean, IQM and bootstrap intervals.

The score of one run (one seed of one configuration) is a metric averaged
over a final window of episodes. Over the runs of a configuration,
:func:`summarize` reports the mean and the interquartile mean (IQM: the mean
of the middle 50 % of the scores, ``scipy.stats.trim_mean(x, 0.25)``), each
with a percentile interval from a *stratified* bootstrap (Agarwal et al.,
"Deep RL at the edge of the statistical precipice", NeurIPS 2021, the
method of ``rliable``): seeds are resampled with replacement separately
within each stratum (e.g. each goal cell or each environment of a
multi-task result), and the statistic is taken over all resampled runs.
Without strata it is the ordinary percentile bootstrap over seeds.

Why not ``rliable`` itself: it pulls in ``arch``, ``seaborn``, ``pandas``
and ``absl-py`` for about forty lines of arithmetic; this module is tested
against a plain reference loop of the same algorithm and against
``scipy.stats.trim_mean``.
"""

from __future__ import annotations

from typing import Sequence

import numpy as np

__all__ = ["final_scores", "final_window", "iqm", "stratified_bootstrap", "summarize", "window_episodes"]

# Bootstrap replicates are evaluated this many elements at a time, or one
# configuration at a time when a single configuration needs more.
_BLOCK_ELEMENTS = 2**24


def iqm(scores: np.ndarray, axis: int = -1) -> np.ndarray:
    """Interquartile mean along ``axis``: sort, drop ``floor(n / 4)`` scores
    at each end, average the rest (equals ``scipy.stats.trim_mean(x, 0.25)``)."""
    x = np.sort(np.asarray(scores, np.float64), axis=axis)
    n = x.shape[axis]
    cut = int(0.25 * n)
    return np.take(x, np.arange(cut, n - cut), axis=axis).mean(axis=axis)


def _statistic(name: str):
    if name == "mean":
        return lambda x: x.mean(axis=-1)
    if name == "iqm":
        return lambda x: iqm(x, axis=-1)
    raise ValueError(f"statistics: unknown statistic {name!r}; valid: 'mean', 'iqm'")


def stratified_bootstrap(scores: np.ndarray, statistic: str = "mean", reps: int = 2000,
                         confidence: float = 0.95, seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Point estimate and percentile interval of ``statistic`` by a stratified bootstrap.

    Args:
      scores: float ``[..., runs, strata]``: leading dims are independent
        configurations; runs are resampled with replacement within each
        stratum (column).
      statistic: ``"mean"`` or ``"iqm"`` over all ``runs * strata`` scores.
      reps: bootstrap replicates.
      confidence: interval coverage, e.g. 0.95.
      seed: NumPy seed of the resampling. Replicate ``r`` resamples stratum
        ``j`` with ``idx[r, j] = rng.integers(0, runs, (reps, strata, runs))``,
        the same indices for every configuration.

    Returns:
      ``(estimate, low, high)``, each ``[...]``.
    """
    x = np.asarray(scores, np.float64)
    if x.ndim < 2:
        raise ValueError(f"scores: expected [..., runs, strata], got shape {x.shape}")
    runs, strata = x.shape[-2:]
    stat = _statistic(statistic)
    lead = x.shape[:-2]
    flat = x.reshape((-1, runs, strata))
    estimate = stat(flat.reshape(len(flat), -1))
    rng = np.random.default_rng(seed)
    idx = rng.integers(0, runs, size=(reps, strata, runs))
    column = np.arange(strata)[None, :, None]
    replicates = np.empty((len(flat), reps))
    per_config = reps * runs * strata
    block = max(1, _BLOCK_ELEMENTS // max(per_config, 1))
    for lo in range(0, len(flat), block):
        part = flat[lo:lo + block]  # [c, runs, strata]
        sampled = part[:, idx, column]  # [c, reps, strata, runs]
        replicates[lo:lo + block] = stat(sampled.reshape(len(part), reps, -1))
    tail = (1.0 - confidence) / 2.0 * 100.0
    low, high = np.percentile(replicates, [tail, 100.0 - tail], axis=-1)
    return estimate.reshape(lead), low.reshape(lead), high.reshape(lead)


def final_window(data, window: int | float | None = None):
    """``data`` (a DataArray or Dataset with an ``episode`` dim) averaged
    over its final episodes, as float64 without the ``episode`` dim.

    Args:
      window: None = the last tenth (at least one episode); an int = that
        many episodes, in ``[1, num_episodes]``; a float in (0, 1] = that
        fraction of the episodes (rounded, at least one).
    """
    n = data.sizes["episode"]
    k = window_episodes(n, window)
    return data.isel(episode=slice(n - k, n)).astype(np.float64).mean("episode")


def window_episodes(num_episodes: int, window: int | float | None = None) -> int:
    """How many final episodes ``window`` means (see :func:`final_window`)."""
    n = num_episodes
    if window is None:
        return max(1, n // 10)
    if isinstance(window, (int, np.integer)) and not isinstance(window, bool):
        if not 1 <= window <= n:
            raise ValueError(f"window: must be an integer in [1, {n}] (episodes), got {window!r}")
        return int(window)
    if isinstance(window, (float, np.floating)) and 0.0 < window <= 1.0:
        return max(1, round(n * float(window)))
    raise ValueError(f"window: must be an integer in [1, {n}] (episodes) or a fraction in (0, 1], got {window!r}")


def final_scores(ds, metric: str = "success", window: int | float | None = None):
    """Per-run scores: ``ds[metric]`` averaged over the final ``window``
    episodes (see :func:`final_window`), as a float DataArray without the
    ``episode`` dim."""
    if metric not in ds:
        raise ValueError(f"metric: {metric!r} is not a variable of the Dataset; have {sorted(ds.data_vars)}")
    values = ds[metric]
    if "episode" not in values.dims:
        return values.astype(np.float64)
    return final_window(values, window)


def summarize(ds, metric: str = "success", window: int | None = None, strata: Sequence[str] = (),
              statistics: Sequence[str] = ("mean", "iqm"), confidence: float = 0.95, reps: int = 2000,
              seed: int = 0):
    """Per-configuration mean and IQM over seeds, with bootstrap intervals.

    Args:
      ds: a sweep Dataset (dims ``(*grid, seed, episode)``) or any Dataset
        with a ``seed`` dim.
      metric: the variable to score (``success``, ``return``, ``length``,
        ``collisions``).
      window: final episodes each run's score averages (default the last
        tenth).
      strata: dims whose entries are resampled separately and pooled into
        one statistic (e.g. ``("goal_row", "goal_col")``); they disappear
        from the result. Other dims stay as configurations.
      statistics: any of ``"mean"``, ``"iqm"``.
      confidence: interval coverage (default 0.95).
      reps: bootstrap replicates (default 2000; rliable uses 50,000).
      seed: seed of the resampling (results are deterministic).

    Note: in a sweep, seed ``s`` uses the same key in every configuration
    (so a cell re-runs alone); runs of different strata with the same seed
    index are therefore paired, not independent as rliable assumes, which
    can make stratified intervals somewhat narrow.

    Returns:
      ``xarray.Dataset`` over the configuration dims with, per statistic
      ``s``, variables ``s``, ``s_low``, ``s_high``, plus ``num_runs``.

    Raises:
      ValueError: no ``seed`` dim, an unknown metric, stratum or statistic,
        ``confidence`` outside (0, 1) or ``reps < 1``.
    """
    import xarray as xr

    if "seed" not in ds.dims:
        raise ValueError(f"ds: expected a 'seed' dim to summarize over, got dims {tuple(ds.dims)}")
    if isinstance(strata, str):
        strata = (strata,)
    if isinstance(statistics, str):
        statistics = (statistics,)
    if isinstance(confidence, bool) or not isinstance(confidence, (int, float, np.floating)) or \
            not 0.0 < float(confidence) < 1.0:
        raise ValueError(f"confidence: must be in (0, 1), got {confidence!r}")
    if isinstance(reps, bool) or not isinstance(reps, (int, np.integer)) or reps < 1:
        raise ValueError(f"reps: must be an integer >= 1, got {reps!r}")
    strata = tuple(strata)
    for s in strata:
        if s not in ds.dims or s in ("seed", "episode"):
            raise ValueError(f"strata: {s!r} is not a configuration dim of the Dataset {tuple(ds.dims)}")
    for s in statistics:
        _statistic(s)
    scores = final_scores(ds, metric, window)
    config_dims = [d for d in scores.dims if d != "seed" and d not in strata]
    scores = scores.transpose(*config_dims, "seed", *strata)
    arr = scores.values.reshape(scores.shape[:len(config_dims) + 1] + (-1,))
    coords = {d: scores.coords[d] for d in config_dims if d in scores.coords}
    out = xr.Dataset(coords=coords)
    for s in statistics:
        est, low, high = stratified_bootstrap(arr, s, reps=reps, confidence=confidence, seed=seed)
        for suffix, v in (("", est), ("_low", low), ("_high", high)):
            out[s + suffix] = (config_dims, v)
            out[s + suffix].attrs["long_name"] = (
                f"{s} of {metric} over seeds" + ("" if not suffix else f", {confidence:.0%} bootstrap "
                                                 f"{'lower' if suffix == '_low' else 'upper'} bound"))
    out["num_runs"] = int(arr.shape[-1] * arr.shape[-2])
    n_episodes = ds[metric].sizes.get("episode")
    used = 0 if n_episodes is None else window_episodes(n_episodes, window)
    out.attrs.update(metric=metric, window=used,
                     strata=",".join(strata), confidence=float(confidence), reps=int(reps), bootstrap_seed=int(seed),
                     method="percentile interval of a stratified bootstrap over seeds (rliable's method)")
    return out
