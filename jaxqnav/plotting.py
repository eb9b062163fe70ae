"""Matplotlib figures from results (imported on demand; never by the dynamics).

Every function takes an ``xarray.Dataset`` (or DataArray) as produced by
:func:`jaxqnav.sweep` and returns a ``matplotlib.figure.Figure``.
"""

from __future__ import annotations

import json

import numpy as np

from .summary import final_window

__all__ = [
    "final_window",
    "save_figure",
    "grid_q_table",
    "grid_rollout",
    "grid_rollout_gif",
    "learning_curves",
    "mean_and_band",
    "param_heatmap",
    "param_heatmaps",
    "point_robot_paths",
    "q_table",
    "sensitivity",
    "smooth",
    "success_by_budget",
    "success_heatmaps",
]


def smooth(values: np.ndarray, window: int) -> np.ndarray:
    """Trailing moving average over the last axis (window 1 = unchanged); the
    first ``window - 1`` points average what is available."""
    values = np.asarray(values, dtype=np.float64)
    window = min(int(window), values.shape[-1])
    if window <= 1:
        return values
    csum = np.cumsum(values, axis=-1)
    out = np.empty_like(csum)
    out[..., :window] = csum[..., :window] / np.arange(1, window + 1)
    out[..., window:] = (csum[..., window:] - csum[..., :-window]) / window
    return out


def mean_and_band(values: np.ndarray, axis: int = 0, level: float = 0.95):
    """Mean over ``axis`` and a normal-approximation confidence band of the mean."""
    from scipy import stats  # noqa: PLC0415 - optional, only for the quantile

    values = np.asarray(values, dtype=np.float64)
    n = values.shape[axis]
    mean = values.mean(axis=axis)
    if n < 2:
        return mean, mean, mean
    se = values.std(axis=axis, ddof=1) / np.sqrt(n)
    z = stats.norm.ppf(0.5 + level / 2)
    return mean, mean - z * se, mean + z * se


def save_figure(fig, path: str, dpi: int = 110, close: bool = False, **savefig_kwargs) -> None:
    """Save ``fig`` as a PNG at ``path`` atomically (a temporary file, then a
    rename); extra keywords go to ``fig.savefig`` (e.g. ``bbox_inches="tight"``).
    ``close`` also closes the figure."""
    from .results import write_atomic

    write_atomic(path, lambda p: fig.savefig(p, dpi=dpi, format="png", **savefig_kwargs))
    if close:
        _pyplot().close(fig)


def _pyplot():
    import sys

    import matplotlib

    # Headless (Agg) by default, but never override a backend already in use:
    # pyplot imported by the user, or a Jupyter kernel's inline backend (where
    # switching to Agg would stop figures from being shown).
    if "matplotlib.pyplot" not in sys.modules and "ipykernel" not in sys.modules:
        matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    return plt


def _plain(v):
    return v.item() if hasattr(v, "item") else v


def _track_memory_of(da, attrs, by, value):
    """The ``track_memory`` of the curve ``by = value`` of ``da`` (already
    selected on the other dims): the dim's value where it is one, else the
    sweep's base hparams (``attrs["base_hparams"]``), else "off"."""
    if by == "track_memory" and value is not None:
        return value
    if "track_memory" in da.coords:
        return da["track_memory"].values
    try:
        return json.loads(attrs.get("base_hparams", "{}")).get("track_memory", "off")
    except (TypeError, ValueError, AttributeError):
        return "off"


def _bound_where_it_holds(da, attrs, by, values, bound):
    """``(bound, dropped)``: ``bound`` without the curves (values of ``by``)
    that have track memory, where it is no bound
    (:func:`jaxqnav.planning.epsilon_greedy_bound_holds`), and whether any
    were dropped (then the plot says why)."""
    from .planning import epsilon_greedy_bound_holds

    if bound is None:
        return None, False
    holds = {None if v is None else _plain(v):
             epsilon_greedy_bound_holds(_track_memory_of(da if v is None else da.sel({by: v}), attrs, by, v))
             for v in values}
    if all(holds.values()):
        return bound, False
    if not isinstance(bound, dict):
        return None, True
    return {k: b for k, b in bound.items() if holds.get(k, True)}, True


def _note_no_bound(ax):
    from .planning import NO_BOUND_WITH_TRACK_MEMORY

    ax.text(0.01, 0.01, NO_BOUND_WITH_TRACK_MEMORY.replace(" (", "\n("), transform=ax.transAxes, fontsize=7,
            va="bottom", ha="left", color="0.3")


def learning_curves(ds, variable: str = "success", by: str | None = None, smoothing: int = 10,
                    select: dict | None = None, ax=None, title: str | None = None,
                    reference: dict | None = None, reference_label: str = "reference",
                    bound: dict | None = None, bound_label: str = "best epsilon-greedy (bound)"):
    """Per-episode ``variable`` as mean over seeds with a 95 % band.

    Args:
      ds: sweep Dataset with dims ``(..., "seed", "episode")``.
      variable: ``"success"``, ``"length"``, ``"return"`` or ``"collisions"``.
      by: one grid dimension drawn as separate lines (others are selected by
        ``select`` or, if not given, at their first value).
      smoothing: trailing moving-average window over episodes (seed 001: 10).
      select: dict of ``dim -> value`` for the other grid dims.
      ax: matplotlib axes to draw into (a new figure otherwise).
      reference: optional ``{value of by (or None): y}`` exact reference values
        (e.g. epsilon-greedy on Q*, the limit of Q-learning), drawn as dashed
        lines in the colour of their curve (one black line when they do not
        depend on ``by``), labelled ``reference_label``.
      bound: optional ``{value of by (or None): y}``, drawn dotted the same way
        and labelled ``bound_label`` (e.g.
        :func:`jaxqnav.planning.best_epsilon_greedy_success`); left out, with
        a note on the axes, for a curve with track memory, where it is no
        bound (:func:`jaxqnav.planning.epsilon_greedy_bound_holds`).
    """
    plt = _pyplot()
    da = ds[variable] if hasattr(ds, "data_vars") else ds
    select = dict(select or {})
    grid_dims = [d for d in da.dims if d not in ("seed", "episode", by)]
    for d in grid_dims:
        select.setdefault(d, da[d].values[0])
    da = da.sel(select)
    if ax is None:
        fig, ax = plt.subplots(figsize=(6, 4))
    else:
        fig = ax.figure
    values = [None] if by is None else list(da[by].values)
    episodes = da["episode"].values
    bound, no_bound = _bound_where_it_holds(da, getattr(ds, "attrs", {}), by, values, bound)
    if no_bound:
        _note_no_bound(ax)
    lines = {}
    for v in values:
        sub = da if v is None else da.sel({by: v})
        curves = smooth(sub.transpose("seed", "episode").values.astype(float), smoothing)
        mean, lo, hi = mean_and_band(curves, axis=0)
        label = None if v is None else f"{by} = {v}"
        (line,) = ax.plot(episodes, mean, label=label)
        ax.fill_between(episodes, lo, hi, color=line.get_color(), alpha=0.25, linewidth=0)
        lines[v] = line
    refs = []
    for table, ls, name in ((reference, "--", reference_label), (bound, ":", bound_label)):
        drawn = [r for r in (table or {}).values() if r is not None and np.isfinite(r)]
        refs += drawn
        # one line when the value does not depend on the plotted dimension
        if drawn and len(drawn) == len(values) and np.ptp(drawn) < 1e-9:
            ax.axhline(drawn[0], color="k", ls=ls, lw=1.2, label=name)
            continue
        for v in values:
            ref = None if table is None else table.get(v if v is None else _plain(v))
            if ref is not None and np.isfinite(ref):
                ax.axhline(ref, color=lines[v].get_color(), ls=ls, lw=1.2,
                           label=name + ("" if v is None else f" ({by} = {v})"))
    ylabels = {"success": "success rate", "length": "episode length (steps)",
               "return": "episode return", "collisions": "collisions per episode"}
    ax.set_xlabel("episode")
    ax.set_ylabel(ylabels.get(variable, variable) + (f" (moving mean of {smoothing})" if smoothing > 1 else ""))
    n_seeds = da.sizes["seed"]
    fixed = ", ".join(f"{k}={v}" for k, v in select.items())
    ax.set_title(title or f"{variable}: mean and 95% band over {n_seeds} seeds" + (f"\n{fixed}" if fixed else ""),
                 fontsize=9)
    if by is not None or refs:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


_POLICY_TITLES = {
    "random_fixed": "random walker, obstacles fixed per trial (Alg. 2 as written)",
    "random": "random walker, obstacles re-drawn every step",
    "learned": "learned (greedy, {table} table)",
    "optimal": "optimal P*_T (exact DP)",
}


def _policy_title(ds, policy) -> str:
    table = "averaged" if ds.attrs.get("table", "mean") == "mean" else "last"
    return _POLICY_TITLES.get(str(policy), str(policy)).format(table=table)


def success_heatmaps(ds, policies=None, max_steps=None, cmap: str = "viridis", num_episodes=None):
    """One panel per (policy, horizon) of a :func:`jaxqnav.success_heatmap`
    Dataset: success probability of every goal cell on a shared 0-1 scale,
    the start marked "S", static obstacles and masked cells grey.

    Args:
      num_episodes: the training budget to show when the Dataset has a
        ``num_episodes`` dim (default: the largest).

    Returns:
      ``matplotlib.figure.Figure`` with ``len(policies) x len(max_steps)``
      image axes and one colour bar.
    """
    plt = _pyplot()
    if "num_episodes" in ds.dims:
        ds = ds.sel(num_episodes=ds["num_episodes"].values[-1] if num_episodes is None else num_episodes)
    policies = list(ds["policy"].values) if policies is None else list(policies)
    horizons = list(ds["max_steps"].values) if max_steps is None else list(max_steps)
    nrow, ncol = len(policies), len(horizons)
    fig, axes = plt.subplots(nrow, ncol, figsize=(2.6 * ncol + 1.0, 2.75 * nrow + 0.4), squeeze=False)
    start = ds.attrs.get("start", [0, 0])
    if isinstance(start, str):
        start = [int(v) for v in start.strip("[]").split(",")]
    obstacles = ds["obstacle_map"].values if "obstacle_map" in ds else None
    cm = plt.get_cmap(cmap).with_extremes(bad="0.75")
    image = None
    for i, policy in enumerate(policies):
        for j, horizon in enumerate(horizons):
            ax = axes[i, j]
            values = ds["success"].sel(policy=policy, max_steps=horizon).values.astype(float)
            image = ax.imshow(np.ma.masked_invalid(values), vmin=0.0, vmax=1.0, cmap=cm, origin="upper")
            if obstacles is not None and obstacles.any():
                r, c = np.nonzero(obstacles)
                ax.scatter(c, r, marker="s", s=18, color="0.35", linewidths=0)
            ax.text(start[1], start[0], "S", ha="center", va="center", color="white", fontsize=9,
                    fontweight="bold")
            ax.set_xticks([])
            ax.set_yticks([])
            if np.isfinite(values).any():
                ax.set_title(f"T = {horizon}: mean {np.nanmean(values):.2f}", fontsize=8)
            else:  # the optimum of a world without an exact model
                ax.set_title(f"T = {horizon}: n/a (no exact model)", fontsize=8)
            if j == 0:
                ax.set_ylabel(_policy_title(ds, policy).replace(", ", ",\n", 1), fontsize=7)
    fig.subplots_adjust(right=0.86, hspace=0.35, wspace=0.08)
    cax = fig.add_axes([0.89, 0.15, 0.02, 0.7])
    bar = fig.colorbar(image, cax=cax)
    bar.set_label("P(reach this goal cell from S within T steps)")
    budget = ds.attrs.get("num_episodes")
    shown = ds["num_episodes"].item() if "num_episodes" in ds.coords else budget
    fig.suptitle(f"{ds.attrs.get('env', '')}: success probability for every goal cell"
                 + (f" (learned: {shown} training episodes)" if shown is not None else ""), fontsize=10)
    return fig


def success_by_budget(ds, max_steps=None, regime=(0.2, 0.3), regime_label="the paper's \"2-3 times in 10 episodes\"",
                      goal=None):
    """Learned success against the training budget, beside both walker readings
    (seed 003): one panel per horizon of a :func:`jaxqnav.success_heatmap`
    Dataset with a ``num_episodes`` dim.

    Each panel draws the learned agents' mean over goal cells (mean and 95 %
    band over seeds of each seed's goal average) against the budget, and as
    horizontal lines the fixed-obstacle walker (``random_fixed``, Algorithm 2
    as written), the re-drawn walker (``random``) and P*_T where present; a
    grey band marks ``regime`` (success 0.2-0.3: "2-3 times in 10").

    Args:
      max_steps: horizons to draw (default all).
      goal: optional ``(row, col)``: draw that goal cell instead of the mean
        over goal cells (e.g. the far corner).

    Returns:
      ``matplotlib.figure.Figure``.
    """
    plt = _pyplot()
    if "num_episodes" not in ds.dims:
        raise ValueError("ds: expected a num_episodes dim (success_heatmap(..., num_episodes=[...]))")
    horizons = list(ds["max_steps"].values) if max_steps is None else list(max_steps)
    budgets = np.asarray(ds["num_episodes"].values, float)
    fig, axes = plt.subplots(1, len(horizons), figsize=(3.6 * len(horizons), 3.9), squeeze=False, sharey=True)

    def over_goals(da):
        return da.sel(row=goal[0], col=goal[1]) if goal is not None else da.mean(("row", "col"))

    styles = {"random_fixed": ("tab:red", "--"), "random": ("tab:orange", ":"), "optimal": ("k", "-.")}
    for ax, t in zip(axes[0], horizons):
        if regime is not None:
            ax.axhspan(*regime, color="0.85", label=regime_label)
        if "learned" in ds["policy"].values:
            per_seed = over_goals(ds["learned_by_seed"].sel(max_steps=t)).transpose("seed", "num_episodes").values
            mean, lo, hi = mean_and_band(per_seed.astype(float), axis=0)
            (line,) = ax.plot(budgets, mean, "o-", ms=4, label=_policy_title(ds, "learned"))
            ax.fill_between(budgets, np.clip(lo, 0, 1), np.clip(hi, 0, 1), color=line.get_color(), alpha=0.25,
                            linewidth=0)
            for b, m in zip(budgets, mean):
                ax.annotate(f"{m:.2f}", (b, m), textcoords="offset points", xytext=(0, 5), ha="center",
                            fontsize=6, color=line.get_color())
        for policy, (colour, ls) in styles.items():
            if policy in ds["policy"].values:
                value = float(over_goals(ds["success"].sel(policy=policy, max_steps=t).isel(num_episodes=0)))
                ax.axhline(value, color=colour, ls=ls, lw=1.2, label=_policy_title(ds, policy))
                ax.annotate(f"{value:.2f}", (budgets[0], value), textcoords="offset points", xytext=(-2, 2),
                            ha="right", fontsize=6, color=colour)
        ax.set_xscale("log")
        ax.set_xticks(budgets, [f"{b:g}" for b in budgets])
        ax.minorticks_off()
        ax.set_xlim(budgets[0] / 1.6, budgets[-1] * 1.3)
        ax.set_ylim(-0.02, 1.05)
        ax.set_xlabel("training episodes (budget)")
        ax.set_title(f"T = {t}", fontsize=9)
        ax.grid(alpha=0.3)
    handles, labels = axes[0, 0].get_legend_handles_labels()
    fig.legend(handles, labels, loc="lower center", ncol=min(len(labels), 3), fontsize=7, frameon=False)
    axes[0, 0].set_ylabel("P(reach the goal within T)" + ("" if goal is not None else ", mean over goal cells"))
    where = f"goal {tuple(goal)}" if goal is not None else "mean over goal cells"
    fig.suptitle(f"{ds.attrs.get('env', '')}: learned success by training budget ({where}; "
                 f"{ds.sizes['seed']} seeds)", fontsize=10)
    fig.tight_layout(rect=(0, 0.12, 1, 1))
    return fig


_VARIABLE_TITLES = {
    "success": "training success (last {window}, exploring)",
    "greedy_success_mean": "greedy test success, averaged table",
    "greedy_success": "greedy test success, last table",
}


def param_heatmap(ds, x: str, y: str, fixed: dict | None = None, variable: str = "success",
                  window: float | int | None = 0.1, ax=None):
    """Mean over seeds of ``variable`` over two grid dimensions of a sweep, the
    others fixed (seed 003 fig. 9-10).

    Args:
      ds: sweep Dataset; x, y: its grid dims; fixed: values of the other grid
        dims (default: their first value).
      variable: a per-episode metric (``"success"``: training success, averaged
        over the final ``window`` of episodes by :func:`final_window`, the one
        final-window rule) or a per-agent variable without an episode dim
        (``"greedy_success_mean"``, ``"greedy_success"``: the test phase).
    """
    plt = _pyplot()
    fixed = dict(fixed or {})
    if variable not in ds:
        raise ValueError(f"variable: {variable!r} is not in the Dataset; have {sorted(ds.data_vars)}")
    for d in ds[variable].dims:
        if d not in (x, y, "seed", "episode"):
            fixed.setdefault(d, ds[d].values[0])
    da = ds[variable].sel(fixed)
    per_seed = final_window(da, window) if "episode" in da.dims else da.astype(np.float64)
    values = per_seed.mean("seed").transpose(y, x)
    if ax is None:
        fig, ax = plt.subplots(figsize=(4.2, 3.6))
    else:
        fig = ax.figure
    probability = variable in _VARIABLE_TITLES
    vmin, vmax = (0.0, 1.0) if probability else (None, None)
    image = ax.imshow(values.values, origin="lower", aspect="auto", vmin=vmin, vmax=vmax, cmap="viridis")
    ax.set_xticks(range(values.sizes[x]), [f"{v:g}" for v in values[x].values])
    ax.set_yticks(range(values.sizes[y]), [f"{v:g}" for v in values[y].values])
    ax.set_xlabel(x)
    ax.set_ylabel(y)
    for (i, j), v in np.ndenumerate(values.values):
        ax.text(j, i, f"{v:.2f}", ha="center", va="center", fontsize=7,
                color="white" if (vmax is None or v < 0.6 * vmax) else "black")
    label = ", ".join(f"{k}={v:g}" if isinstance(v, (int, float, np.number)) else f"{k}={v}" for k, v in fixed.items())
    what = f"{window:.0%} of episodes" if isinstance(window, float) else (
        "tenth of episodes" if window is None else f"{window} episodes")
    name = _VARIABLE_TITLES.get(variable, f"final {variable}").format(window=what)
    ax.set_title(f"{name}\n({label})", fontsize=8)
    fig.colorbar(image, ax=ax, shrink=0.85)
    return fig


def param_heatmaps(ds, fixed: dict | None = None, variable: str = "success", window: float = 0.1,
                   dims=("alpha", "gamma", "epsilon")):
    """The three pairwise panels (alpha, gamma), (alpha, epsilon), (gamma,
    epsilon), each with the third dimension held at ``fixed`` (seed 003);
    ``variable``: training ``"success"`` or the test phase
    ``"greedy_success_mean"`` / ``"greedy_success"`` (see :func:`param_heatmap`)."""
    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    fixed = dict(fixed or {})
    a, b, c = dims
    for ax, (x, y, z) in zip(axes, [(a, b, c), (a, c, b), (b, c, a)]):
        keep = {k: v for k, v in fixed.items() if k not in (x, y)}
        param_heatmap(ds, x, y, keep, variable=variable, window=window, ax=ax)
    fig.tight_layout()
    return fig


def point_robot_paths(env, params, paths=(), labels=(), sensor_pose=None, ax=None, title: str | None = None):
    """The arena, the circles, start and target, and robot paths.

    Args:
      env, params: a :class:`jaxqnav.envs.PointRobot` and its params.
      paths: sequence of float ``[T, 2]`` arrays of positions.
      labels: one label per path.
      sensor_pose: optional ``(x, y, theta)``: draw the sensor fan (rays to
        their measured distances) from that pose.
    """
    plt = _pyplot()
    from matplotlib.patches import Circle, Rectangle  # noqa: PLC0415

    if ax is None:
        fig, ax = plt.subplots(figsize=(6.4, 5.2))
    else:
        fig = ax.figure
    w, h = (float(v) for v in np.asarray(params.arena))
    ax.add_patch(Rectangle((0, 0), w, h, fill=False, lw=1.5, color="k"))
    for (cx, cy), r in zip(np.asarray(params.centers), np.asarray(params.radii)):
        ax.add_patch(Circle((cx, cy), r, color="0.55"))
    for path, label in zip(paths, list(labels) + [None] * len(paths)):
        path = np.asarray(path)
        ax.plot(path[:, 0], path[:, 1], "-", lw=1.2, label=label)
    sx, sy = np.asarray(params.start)
    ax.plot(sx, sy, marker="*", ms=14, color="tab:green", ls="", label="start")
    if env.spec.task == "goal":
        tx, ty = np.asarray(params.target)
        ax.add_patch(Circle((tx, ty), float(params.target_radius), fill=False, color="tab:red", ls="--"))
        ax.plot(tx, ty, marker="*", ms=14, color="tab:red", ls="", label="target")
    if sensor_pose is not None:
        import jax.numpy as jnp  # noqa: PLC0415

        from .envs.point_robot import ray_distances  # noqa: PLC0415

        x, y, th = sensor_pose
        d = np.asarray(ray_distances(jnp.float32(x), jnp.float32(y), jnp.float32(th), env.ray_angles,
                                     params.centers, params.radii, params.arena, params.sensor_range))
        for a, dist in zip(env.ray_angles, d):
            ax.plot([x, x + dist * np.cos(th + a)], [y, y + dist * np.sin(th + a)], color="tab:orange", lw=0.6,
                    alpha=0.7)
    ax.set_xlim(-0.02 * w, 1.02 * w)
    ax.set_ylim(-0.02 * h, 1.02 * h)
    ax.set_aspect("equal")
    ax.set_xlabel("x")
    ax.set_ylabel("y")
    if title:
        ax.set_title(title, fontsize=10)
    ax.legend(fontsize=8, loc="upper left")
    return fig


def q_table(q, action_names=None, ax=None, title: str | None = None, state_label: str = "state"):
    """A state x action picture of a Q-table (seed 001, Fig. 5), the greedy
    action of each visited state marked.

    Args:
      q: float ``[S, A]``.
      action_names: labels of the actions.
    """
    plt = _pyplot()
    q = np.asarray(q, dtype=float)
    if ax is None:
        fig, ax = plt.subplots(figsize=(max(3.0, 0.9 * q.shape[1] + 2), 6))
    else:
        fig = ax.figure
    visited = np.any(q != 0, axis=1)
    vmax = np.max(np.abs(q)) or 1.0
    image = ax.imshow(q, aspect="auto", cmap="RdBu_r", vmin=-vmax, vmax=vmax, interpolation="nearest")
    best = np.argmax(q, axis=1)
    rows = np.flatnonzero(visited)
    ax.scatter(best[rows], rows, marker=".", s=6, color="k", label="greedy action")
    names = list(action_names) if action_names is not None else [str(a) for a in range(q.shape[1])]
    ax.set_xticks(range(q.shape[1]), names, rotation=30, ha="right", fontsize=8)
    ax.set_xlabel("action")
    ax.set_ylabel(state_label)
    ax.set_title(title or f"Q-table ({visited.sum()} of {len(q)} states visited)", fontsize=9)
    fig.colorbar(image, ax=ax, label="Q(s, a)")
    ax.legend(fontsize=7, loc="upper right")
    return fig


# ------------------------------------------------------------------ sensitivity
def _as_dataarray(data, variable):
    if hasattr(data, "data_vars"):
        return data[variable]
    if hasattr(data, "dims"):
        return data
    raise TypeError(f"expected an xarray Dataset or DataArray, got {type(data).__name__}")


def _fmt(v):
    v = _plain(v)
    return f"{v:g}" if isinstance(v, (int, float)) and not isinstance(v, bool) else str(v)


def sensitivity(ds, param: str, variable: str = "success", window=0.1, by: str | None = None,
                select: dict | None = None, ax=None, reference=None, reference_label: str = "reference",
                logx: bool | None = None, even: bool = False, title: str | None = None,
                bound=None, bound_label: str = "best epsilon-greedy (bound)"):
    """Final ``variable`` against one hyperparameter, mean and 95 % band over seeds.

    Each seed's value is its mean over the final ``window`` of episodes
    (:func:`final_window`); the curve is the mean over seeds and the band
    its normal-approximation 95 % interval (seed 003's sensitivity to alpha,
    gamma, epsilon and the horizon T).

    Args:
      ds: sweep Dataset (or DataArray) with dims ``(..., param, ..., "seed", "episode")``.
      param: the grid dim on the x axis (``"alpha"``, ``"gamma"``, ``"epsilon"``,
        ``"max_steps"``, ...).
      variable: metric (``"success"``, ``"length"``, ``"return"``, ``"collisions"``).
      window: final-episode window (fraction or number of episodes).
      by: optional grid dim drawn as one line per value.
      select: ``dim -> value`` for the other grid dims (default their first value).
      ax: axes to draw into (a new figure otherwise).
      reference: exact reference values drawn dashed (e.g. epsilon-greedy on
        Q*, the limit of Q-learning), labelled ``reference_label``: a sequence
        aligned with ``ds[param]`` (one black line), or ``{value of by:
        sequence}`` (one line per curve, in its colour).
      bound: the same, drawn dotted and labelled ``bound_label`` (e.g. the
        best epsilon-greedy success, :func:`jaxqnav.planning.best_epsilon_greedy_success`);
        left out, with a note, for a curve with track memory (as in
        :func:`learning_curves`).
      logx: log-scaled x axis (default: when the positive values span more
        than a factor of 20).
      even: place the values evenly, labelled by value (e.g. gamma 0.9, 0.95,
        0.99, 1), instead of on a numeric axis.

    Returns:
      ``matplotlib.figure.Figure``.
    """
    plt = _pyplot()
    da = _as_dataarray(ds, variable)
    if param not in da.dims:
        raise ValueError(f"param: {param!r} is not a dim of the data; dims: {list(da.dims)}")
    if by is not None and by not in da.dims:
        raise ValueError(f"by: {by!r} is not a dim of the data; dims: {list(da.dims)}")
    select = dict(select or {})
    for d in da.dims:
        if d not in (param, by, "seed", "episode"):
            select.setdefault(d, da[d].values[0])
    da = da.sel({k: v for k, v in select.items() if k in da.dims})
    # a per-episode metric is scored on its final window; a per-agent one
    # (the test phase, e.g. "greedy_success_mean") is used as it is
    per_seed = final_window(da, window) if "episode" in da.dims else da.astype(np.float64)
    if ax is None:
        fig, ax = plt.subplots(figsize=(5, 3.6))
    else:
        fig = ax.figure
    x = np.arange(da.sizes[param], dtype=float) if even else np.asarray(da[param].values, dtype=float)
    groups = [None] if by is None else list(da[by].values)
    bound, no_bound = _bound_where_it_holds(da, getattr(ds, "attrs", {}), by, groups, bound)
    if no_bound:
        _note_no_bound(ax)
    for g in groups:
        sub = per_seed if g is None else per_seed.sel({by: g})
        values = sub.transpose("seed", param).values
        mean, lo, hi = mean_and_band(values, axis=0)
        (line,) = ax.plot(x, mean, marker="o", ms=4, label=None if g is None else f"{by} = {_fmt(g)}")
        ax.fill_between(x, lo, hi, color=line.get_color(), alpha=0.25, linewidth=0)
        if isinstance(reference, dict) and reference.get(_plain(g) if g is not None else None) is not None:
            ax.plot(x, np.asarray(reference[_plain(g) if g is not None else None], float), ls="--", lw=1,
                    color=line.get_color(), label=f"{reference_label}" + ("" if g is None else f" ({by} = {_fmt(g)})"))
        if isinstance(bound, dict) and bound.get(_plain(g) if g is not None else None) is not None:
            ax.plot(x, np.asarray(bound[_plain(g) if g is not None else None], float), ls=":", lw=1.4,
                    color=line.get_color(), label=f"{bound_label}" + ("" if g is None else f" ({by} = {_fmt(g)})"))
    if reference is not None and not isinstance(reference, dict):
        ax.plot(x, np.asarray(reference, float), ls="--", lw=1, color="k", label=reference_label)
    if bound is not None and not isinstance(bound, dict):
        ax.plot(x, np.asarray(bound, float), ls=":", lw=1.4, color="k", label=bound_label)
    if even:
        logx = False
    if logx is None:
        pos = x[x > 0]
        logx = len(pos) == len(x) and len(x) > 1 and pos.max() / pos.min() > 20
    if logx:
        ax.set_xscale("log")
    if len(x) <= 8 or even:
        ax.set_xticks(x, [_fmt(v) for v in da[param].values])
        ax.minorticks_off()
    if variable in ("success", "greedy_success", "greedy_success_mean"):
        ax.set_ylim(-0.03, 1.03)
    ylabels = {"success": "final success rate", "length": "final episode length (steps)",
               "return": "final episode return", "collisions": "final collisions per episode",
               "greedy_success_mean": "greedy test success (averaged table)",
               "greedy_success": "greedy test success (last table)"}
    names = {"max_steps": "horizon T (max steps)"}
    ax.set_xlabel(names.get(param, param))
    ax.set_ylabel(ylabels.get(variable, f"final {variable}"))
    n_seeds = da.sizes["seed"]
    fixed = ", ".join(f"{k}={_fmt(v)}" for k, v in select.items())
    what = f"last {window:.0%} of episodes" if isinstance(window, float) else f"last {window} episodes"
    ax.set_title(title or f"{variable} ({what}), mean and 95% band over {n_seeds} seeds"
                 + (f"\n{fixed}" if fixed else ""), fontsize=9)
    if by is not None or reference is not None or bound is not None:
        ax.legend(fontsize=8)
    ax.grid(alpha=0.3)
    return fig


# ------------------------------------------------------------------ grid pictures
def _rollout_arrays(path):
    def get(name):
        return np.asarray(path[name] if isinstance(path, dict) else getattr(path, name))

    cells = get("cells").astype(int)
    obstacles = get("obstacles").astype(int)
    length = int(get("length"))
    success = bool(get("success"))
    return cells, obstacles.reshape(len(cells), -1), length, success


def _draw_grid_frame(ax, env, params, cells, obstacles, t, success_at_end=False, length=None):
    """Draw frame ``t`` of an episode; returns ``update(t)`` that redraws only
    what moves (obstacles, path, robot, title), for animations."""
    spec = env.spec
    h, w = spec.height, spec.width
    walls = np.asarray(params.obstacle_map, bool)
    ax.imshow(np.where(walls, 0.35, 1.0), cmap="gray", vmin=0.0, vmax=1.0, origin="upper",
              extent=(-0.5, w - 0.5, h - 0.5, -0.5))
    ax.set_xticks(np.arange(-0.5, w, 1), minor=True)
    ax.set_yticks(np.arange(-0.5, h, 1), minor=True)
    ax.grid(which="minor", color="0.85", lw=0.5)
    ax.tick_params(which="both", length=0, labelbottom=False, labelleft=False)
    marker_size = max(6.0, 900.0 / max(h, w) ** 1.3)
    shown = ax.scatter([], [], marker="s", s=marker_size, color="tab:gray", label="obstacles")
    sr, sc = (int(v) for v in np.asarray(params.start))
    gr, gc = (int(v) for v in np.asarray(params.goal))
    ax.text(sc, sr, "S", ha="center", va="center", fontsize=8, fontweight="bold", color="tab:green")
    ax.plot(gc, gr, marker="*", ms=11, color="tab:red", ls="")
    (trail,) = ax.plot([], [], "-", color="tab:blue", lw=1.2, alpha=0.8)
    (robot,) = ax.plot([], [], "o", color="tab:blue", ms=6)
    ax.set_xlim(-0.5, w - 0.5)
    ax.set_ylim(h - 0.5, -0.5)

    def update(t):
        obs = np.unique(obstacles[t]) if obstacles.shape[1] else np.zeros(0, int)
        shown.set_offsets(np.column_stack([obs % w, obs // w]).astype(float).reshape(-1, 2))
        past = cells[:t + 1]
        trail.set_data(past % w, past // w)
        robot.set_data([cells[t] % w], [cells[t] // w])
        done = length is not None and t >= length
        ax.set_title(f"t = {t}" + (" (goal)" if done and success_at_end else ""), fontsize=8)
        return shown, trail, robot

    update(t)
    return update


def grid_rollout(env, params, path, frames=None, max_frames: int = 12, ncols: int = 6,
                 title: str | None = None):
    """A grid-world episode as small multiples: one panel per step shown, with
    the obstacles of that step (grey squares), static walls, start "S", goal
    (red star), the path so far and the robot (blue dot).

    Args:
      env, params: a :class:`jaxqnav.GridWorld` and its params.
      path: :func:`jaxqnav.rollout` output (or a dict with ``cells``
        int ``[T + 1]``, ``obstacles`` int ``[T + 1, K]``, ``length``, ``success``).
      frames: step indices to draw (default: up to ``max_frames`` evenly spaced
        steps from 0 to the episode's length, both included).
      ncols: panels per row.

    Returns:
      ``matplotlib.figure.Figure`` with one image axes per frame.
    """
    plt = _pyplot()
    cells, obstacles, length, success = _rollout_arrays(path)
    if frames is None:
        n = min(length + 1, max(1, int(max_frames)))
        frames = np.unique(np.round(np.linspace(0, length, n)).astype(int))
    frames = [int(t) for t in frames]
    if any(t < 0 or t >= len(cells) for t in frames):
        raise ValueError(f"frames: indices must be in [0, {len(cells) - 1}], got {frames}")
    ncols = max(1, min(int(ncols), len(frames)))
    nrows = -(-len(frames) // ncols)
    fig, axes = plt.subplots(nrows, ncols, figsize=(1.9 * ncols, 2.0 * nrows + 0.4), squeeze=False)
    for ax, t in zip(axes.flat, frames):
        _draw_grid_frame(ax, env, params, cells, obstacles, t, success, length)
    for ax in list(axes.flat)[len(frames):]:
        ax.set_visible(False)
    outcome = "reached the goal" if success else "did not reach the goal"
    fig.suptitle(title or f"{getattr(env, 'name', 'grid')}: {outcome} in {length} steps", fontsize=10)
    fig.tight_layout()
    return fig


def grid_rollout_gif(env, params, path, filename: str, fps: int = 4, dpi: int = 80, frames=None):
    """Save an episode as an animated GIF (matplotlib.animation + PillowWriter).

    Args:
      env, params, path: as for :func:`grid_rollout`.
      filename: where the GIF goes.
      fps, dpi: frames per second and resolution.
      frames: step indices to show (default every step from 0 to the
        episode's length; about 35 ms of drawing each).

    Returns:
      ``filename``, or None (with a warning that says why) when matplotlib has
      no Pillow writer.
    """
    import warnings

    plt = _pyplot()
    from matplotlib import animation

    if not animation.writers.is_available("pillow"):
        warnings.warn("grid_rollout_gif: matplotlib has no 'pillow' animation writer (install Pillow); "
                      "no GIF written", RuntimeWarning, stacklevel=2)
        return None
    cells, obstacles, length, success = _rollout_arrays(path)
    fig, ax = plt.subplots(figsize=(3.2, 3.4))
    update = _draw_grid_frame(ax, env, params, cells, obstacles, 0, success, length)
    frames = range(length + 1) if frames is None else [int(t) for t in frames]
    anim = animation.FuncAnimation(fig, update, frames=frames, interval=1000 // max(1, fps))
    anim.save(filename, writer=animation.PillowWriter(fps=fps), dpi=dpi)
    plt.close(fig)
    return filename


def grid_q_table(env, params, q, ax=None, title: str | None = None, value_label: str = "V(s) = max_a Q(s, a)"):
    """A grid world's Q-table over the map: V = max_a Q as colours and an arrow
    for every greedy action (all tied maxima; none where every action ties,
    e.g. unvisited cells); static obstacles masked grey, start "S", goal "G".

    Args:
      env, params: a :class:`jaxqnav.GridWorld` and its params.
      q: float ``[num_states, num_actions]``. With the ``cell+neighbours``
        observation each cell shows the row the robot sees there when no
        moving obstacle is next to it (the bits of off-grid and wall
        neighbours set, the others clear).

    Returns:
      ``matplotlib.figure.Figure`` (one image, one quiver, a colour bar).
    """
    plt = _pyplot()
    spec = env.spec
    h, w = spec.height, spec.width
    q = np.asarray(q, dtype=float)
    if q.shape != (env.num_states, env.num_actions):
        raise ValueError(f"q: shape {q.shape} does not match the environment's "
                         f"(num_states, num_actions) = {(env.num_states, env.num_actions)}")
    per_cell = env.num_states // (h * w)
    wall_map = np.asarray(params.obstacle_map, bool)
    walls = wall_map.reshape(-1)
    if per_cell == 1:
        q_cell = q
    else:
        # bit i (up, down, left, right = 1, 2, 4, 8): that neighbour is off the grid or occupied
        padded = np.pad(wall_map, 1, constant_values=True)
        bits = (padded[:-2, 1:-1] * 1 | padded[2:, 1:-1] * 2 | padded[1:-1, :-2] * 4 | padded[1:-1, 2:] * 8)
        q_cell = q.reshape(h * w, per_cell, -1)[np.arange(h * w), bits.reshape(-1)]
    goal = int(np.asarray(params.goal)[0]) * w + int(np.asarray(params.goal)[1])
    v = q_cell.max(axis=1)
    image_values = np.ma.masked_array(v.reshape(h, w), mask=walls.reshape(h, w))
    if ax is None:
        fig, ax = plt.subplots(figsize=(0.45 * w + 1.8, 0.45 * h + 0.8))
    else:
        fig = ax.figure
    cmap = plt.get_cmap("viridis").with_extremes(bad="0.55")
    image = ax.imshow(image_values, cmap=cmap, origin="upper", interpolation="nearest")
    ties = q_cell >= v[:, None] - 1e-12
    draw = ties & ~np.all(ties, axis=1, keepdims=True)
    draw[walls] = False
    draw[goal] = False
    cell_idx, action_idx = np.nonzero(draw)
    deltas = np.asarray(env.action_deltas, float)[action_idx]
    norm = np.linalg.norm(deltas, axis=1, keepdims=True)
    deltas = 0.38 * deltas / np.maximum(norm, 1e-9)
    ax.quiver(cell_idx % w, cell_idx // w, deltas[:, 1], deltas[:, 0], angles="xy", scale_units="xy", scale=1,
              pivot="middle", color="white", width=0.006, headwidth=4, label="greedy action")
    sr, sc = (int(x) for x in np.asarray(params.start))
    ax.text(sc, sr, "S", ha="center", va="center", fontsize=9, fontweight="bold", color="tab:red")
    ax.text(goal % w, goal // w, "G", ha="center", va="center", fontsize=9, fontweight="bold", color="tab:red")
    ax.set_xticks(range(w))
    ax.set_yticks(range(h))
    ax.tick_params(labelsize=7)
    ax.set_xlabel("column")
    ax.set_ylabel("row")
    ax.set_title(title or f"greedy actions and {value_label}", fontsize=9)
    fig.colorbar(image, ax=ax, shrink=0.85, label=value_label)
    return fig
