"""Plots render (Agg) with the expected content."""

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import pytest  # noqa: E402

import jaxqnav as jq  # noqa: E402
from jaxqnav.plotting import learning_curves, mean_and_band, smooth  # noqa: E402


@pytest.fixture(scope="module")
def ds(teleport):
    env, params = teleport
    return jq.sweep(env, params, grid={"alpha": [0.1, 0.5], "gamma": [0.9]}, num_seeds=4, num_episodes=12)


def test_learning_curves_content(ds):
    fig = learning_curves(ds, "success", by="alpha", smoothing=3)
    ax = fig.axes[0]
    assert len(ax.lines) == 2
    assert len(ax.collections) == 2  # one band per line
    assert ax.get_xlabel() == "episode" and "success" in ax.get_ylabel()
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["alpha = 0.1", "alpha = 0.5"]
    assert "4 seeds" in ax.get_title()
    # a reference shared by both curves is one black dashed line; the bound one dotted line per curve
    fig = learning_curves(ds, "success", by="alpha", reference={0.1: 0.8, 0.5: 0.8}, reference_label="limit",
                          bound={0.1: 0.9, 0.5: 0.95})
    ax = fig.axes[0]
    dashed = [line for line in ax.lines if line.get_linestyle() == "--"]
    dotted = [line for line in ax.lines if line.get_linestyle() == ":"]
    assert len(dashed) == 1 and dashed[0].get_ydata()[0] == 0.8
    assert sorted(line.get_ydata()[0] for line in dotted) == [0.9, 0.95]
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert "limit" in labels and "best epsilon-greedy (bound) (alpha = 0.5)" in labels


def test_smooth_and_band():
    x = np.array([[1.0, 2.0, 3.0, 4.0]])
    np.testing.assert_allclose(smooth(x, 2), [[1.0, 1.5, 2.5, 3.5]])
    np.testing.assert_allclose(smooth(x, 1), x)
    mean, lo, hi = mean_and_band(np.array([[0.0], [2.0]]), axis=0)
    assert mean[0] == 1.0 and lo[0] < 1.0 < hi[0]


def test_success_heatmaps_panels():
    from jaxqnav.envs import GridSpec, GridWorld
    from jaxqnav.plotting import success_heatmaps

    env = GridWorld(GridSpec(height=3, width=3, n_obstacles=1, motion="teleport"), name="T3")
    params = env.make_params(start=(0, 0), goal=(2, 2))
    hm = jq.success_heatmap(env, params, max_steps=(3, 6), num_seeds=2, num_episodes=[2, 5], num_trials=10,
                            monte_carlo=False)
    fig = success_heatmaps(hm)
    panels = [ax for ax in fig.axes if ax.images and ax.get_title()]
    assert len(panels) == 8
    assert all(ax.images[0].get_clim() == (0.0, 1.0) for ax in panels)  # shared colour scale
    assert any("S" == t.get_text() for t in panels[0].texts)
    assert panels[0].get_title().startswith("T = 3: mean")
    assert "obstacles fixed per trial" in panels[0].get_ylabel() and "re-drawn" in panels[2].get_ylabel()
    assert "averaged table" in panels[4].get_ylabel() and "optimal" in panels[6].get_ylabel()
    assert "P(reach" in fig.axes[-1].get_ylabel() and "5 training episodes" in fig._suptitle.get_text()
    learned = hm["success"].sel(policy="learned", max_steps=6, num_episodes=5).values
    np.testing.assert_allclose(panels[5].images[0].get_array().filled(np.nan), learned, equal_nan=True)
    fig = success_heatmaps(hm, num_episodes=2)
    assert "2 training episodes" in fig._suptitle.get_text()


def test_success_by_budget_draws_learned_against_budget_beside_both_walkers():
    from jaxqnav.envs import GridSpec, GridWorld
    from jaxqnav.plotting import success_by_budget

    env = GridWorld(GridSpec(height=3, width=3, n_obstacles=1, motion="teleport"), name="T3")
    params = env.make_params(start=(0, 0), goal=(2, 2))
    hm = jq.success_heatmap(env, params, max_steps=(3, 6), num_seeds=3, num_episodes=[1, 4, 9], num_trials=20,
                            monte_carlo=False)
    fig = success_by_budget(hm)
    ax = fig.axes[1]
    learned = [line for line in ax.lines if line.get_marker() == "o"][0]
    np.testing.assert_allclose(learned.get_xdata(), [1, 4, 9])
    expected = hm["learned_by_seed"].sel(max_steps=6).mean(("row", "col", "seed")).values
    np.testing.assert_allclose(learned.get_ydata(), expected, rtol=1e-6)
    labels = [t.get_text() for t in fig.legends[0].get_texts()]
    assert any("2-3 times in 10" in t for t in labels)
    assert any(t.startswith("random walker, obstacles fixed per trial") for t in labels)
    assert any("re-drawn" in t for t in labels) and any("optimal" in t for t in labels)
    fixed = float(hm["success"].sel(policy="random_fixed", max_steps=6).isel(num_episodes=0).mean())
    dashed = [line for line in ax.lines if line.get_linestyle() == "--"]
    assert len(dashed) == 1 and dashed[0].get_ydata()[0] == pytest.approx(fixed)
    with pytest.raises(ValueError, match="num_episodes"):
        success_by_budget(hm.isel(num_episodes=0))


def test_param_heatmaps(teleport):
    from jaxqnav.plotting import param_heatmap, param_heatmaps

    env, params = teleport
    sw = jq.sweep(env, params, grid={"alpha": [0.1, 0.5], "gamma": [0.9, 0.99], "epsilon": [0.1, 0.3]},
                  num_seeds=2, num_episodes=6, hp=jq.HParams(max_steps=20))
    fig = param_heatmap(sw, "alpha", "gamma", {"epsilon": 0.1})
    ax = fig.axes[0]
    assert ax.get_xlabel() == "alpha" and ax.get_ylabel() == "gamma"
    assert ax.images[0].get_array().shape == (2, 2) and len(ax.texts) == 4
    from jaxqnav.summary import final_window

    expected = final_window(sw["success"].sel(epsilon=0.1), 0.1).mean("seed").transpose("gamma", "alpha").values
    np.testing.assert_allclose(ax.images[0].get_array(), expected)
    assert ax.get_title().startswith("training success (last 10% of episodes, exploring)")
    assert "last last" not in ax.get_title()
    assert param_heatmap(sw, "alpha", "gamma", {"epsilon": 0.1}, window=3).axes[0].get_title().startswith(
        "training success (last 3 episodes, exploring)")
    assert param_heatmap(sw, "alpha", "gamma", {"epsilon": 0.1}, window=None).axes[0].get_title().startswith(
        "training success (last tenth of episodes, exploring)")
    fig = param_heatmaps(sw, {"alpha": 0.1, "gamma": 0.9, "epsilon": 0.1})
    assert sum(1 for a in fig.axes if a.images) == 3
    # the test phase: one value per agent, no episode window
    fig = param_heatmaps(sw, {"alpha": 0.1, "gamma": 0.9, "epsilon": 0.1}, variable="greedy_success_mean")
    ax = fig.axes[0]
    assert ax.get_title().startswith("greedy test success, averaged table")
    expected = sw["greedy_success_mean"].sel(epsilon=0.1).mean("seed").transpose("gamma", "alpha").values
    np.testing.assert_allclose(ax.images[0].get_array(), expected, rtol=1e-6)
    with pytest.raises(ValueError, match="variable: 'greedy'"):
        param_heatmap(sw, "alpha", "gamma", variable="greedy")


def test_point_robot_paths_and_sensor_fan():
    from jaxqnav.plotting import point_robot_paths

    env, params = jq.make("PointRobot-Goal-30")
    path = np.array([[10.0, 15.0], [11.0, 15.0], [12.0, 16.0]])
    fig = point_robot_paths(env, params, [path], ["a path"], sensor_pose=(10.0, 15.0, 0.0), title="t")
    ax = fig.axes[0]
    circles = [p for p in ax.patches if type(p).__name__ == "Circle"]
    assert len(circles) == 30 + 1  # the obstacles and the target zone
    assert np.array_equal(ax.lines[0].get_xydata(), path)
    assert sum(1 for line in ax.lines if line.get_color() == "tab:orange") == len(env.ray_angles)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["a path", "start", "target"]


def test_q_table_marks_greedy_actions_of_visited_states():
    from jaxqnav.plotting import q_table

    q = np.zeros((5, 3))
    q[1] = [0.0, 2.0, -1.0]
    q[3] = [-3.0, -1.0, -2.0]
    fig = q_table(q, ["f", "l", "r"])
    ax = fig.axes[0]
    assert ax.images[0].get_array().shape == (5, 3)
    assert np.array_equal(ax.collections[0].get_offsets(), [[1, 1], [1, 3]])
    assert "2 of 5 states visited" in ax.get_title()
    assert ax.images[0].get_clim() == (-3.0, 3.0)


def test_sensitivity_curves_one_line_per_value_with_bands(teleport):
    from jaxqnav.plotting import final_window, sensitivity

    env, params = teleport
    sw = jq.sweep(env, params, grid={"alpha": [0.01, 0.1, 1.0], "epsilon": [0.1, 0.5]}, num_seeds=3,
                  num_episodes=10, hp=jq.HParams(max_steps=20))
    fig = sensitivity(sw, "alpha", by="epsilon", window=0.5, reference={0.1: [0.5, 0.6, 0.7]},
                      reference_label="epsilon-greedy on Q*")
    ax = fig.axes[0]
    curves = [line for line in ax.lines if line.get_marker() == "o"]
    assert len(curves) == 2 and len(ax.collections) == 2  # one band per curve
    assert ax.get_xscale() == "log" and ax.get_xlabel() == "alpha" and "success" in ax.get_ylabel()
    expected = final_window(sw["success"].sel(epsilon=0.1), 5).mean("seed").values
    np.testing.assert_allclose(curves[0].get_ydata(), expected)
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert labels == ["epsilon = 0.1", "epsilon-greedy on Q* (epsilon = 0.1)", "epsilon = 0.5"]
    assert "3 seeds" in ax.get_title()
    # other dims selected: one line, a shared reference and a bound
    fig = sensitivity(sw, "epsilon", select={"alpha": 0.1}, reference=[0.9, 0.5], bound=[0.95, 0.6], logx=False)
    ax = fig.axes[0]
    assert len(ax.lines) == 3 and len(ax.collections) == 1 and "alpha=0.1" in ax.get_title()
    np.testing.assert_allclose(ax.lines[1].get_ydata(), [0.9, 0.5])
    np.testing.assert_allclose(ax.lines[2].get_ydata(), [0.95, 0.6])
    assert ax.lines[2].get_linestyle() == ":"
    assert [t.get_text() for t in ax.get_legend().get_texts()] == ["reference", "best epsilon-greedy (bound)"]
    fig = sensitivity(sw, "alpha", select={"epsilon": 0.1}, even=True)
    ax = fig.axes[0]
    assert ax.get_xscale() == "linear" and list(ax.lines[0].get_xdata()) == [0.0, 1.0, 2.0]
    assert [t.get_text() for t in ax.get_xticklabels()] == ["0.01", "0.1", "1"]
    with pytest.raises(ValueError, match="param"):
        sensitivity(sw, "gamma")


def _toy_grid():
    from jaxqnav.envs import GridSpec, GridWorld

    env = GridWorld(GridSpec(height=4, width=5, n_obstacles=3, motion="teleport"), name="T45")
    return env, env.make_params(start=(0, 0), goal=(3, 4))


def test_grid_rollout_frames_show_robot_and_obstacles_of_each_step():
    import jax

    from jaxqnav.plotting import grid_rollout

    env, params = _toy_grid()
    q = np.zeros((env.num_states, env.num_actions), np.float32)
    path = jq.rollout(env, params, q, jax.random.key(3), max_steps=8)
    fig = grid_rollout(env, params, path, frames=[0, 1, 2, 5], ncols=2)
    panels = [ax for ax in fig.axes if ax.images]
    assert len(panels) == 4 and [ax.get_title()[:5] for ax in panels] == ["t = 0", "t = 1", "t = 2", "t = 5"]
    cells, obstacles = np.asarray(path.cells), np.asarray(path.obstacles)
    for ax, t in zip(panels, [0, 1, 2, 5]):
        robot = ax.lines[-1].get_xydata()[0]
        assert tuple(robot) == (cells[t] % 5, cells[t] // 5)
        shown = ax.collections[0].get_offsets()
        assert len(shown) == len(np.unique(obstacles[t]))
        assert {(int(x), int(y)) for x, y in shown} == {(c % 5, c // 5) for c in obstacles[t]}
        assert any(t_.get_text() == "S" for t_ in ax.texts)
    fig = grid_rollout(env, params, path, max_frames=3)
    assert sum(1 for ax in fig.axes if ax.images) == min(3, int(path.length) + 1)


def test_grid_rollout_gif_written_or_skipped(tmp_path, monkeypatch):
    import jax
    from matplotlib import animation

    from jaxqnav.plotting import grid_rollout_gif

    env, params = _toy_grid()
    q = np.zeros((env.num_states, env.num_actions), np.float32)
    path = jq.rollout(env, params, q, jax.random.key(0), max_steps=4)
    out = grid_rollout_gif(env, params, path, str(tmp_path / "ep.gif"), fps=2)
    from PIL import Image

    with Image.open(out) as im:
        assert im.n_frames == int(path.length) + 1
    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    with pytest.warns(RuntimeWarning, match="pillow"):
        assert grid_rollout_gif(env, params, path, str(tmp_path / "no.gif")) is None
    assert not (tmp_path / "no.gif").exists()


def test_grid_q_table_arrows_and_values():
    from jaxqnav.envs import GridSpec, GridWorld
    from jaxqnav.plotting import grid_q_table

    env = GridWorld(GridSpec(height=3, width=3, n_obstacles=0, motion="static"), name="S3")
    params = env.make_params(start=(0, 0), goal=(2, 2), obstacle_map="...\n.#.\n...")
    q = np.zeros((9, 4), np.float32)
    q[0] = [0.0, 0.5, 0.1, 0.5]  # down and right tie
    q[1] = [-1.0, -1.0, -1.0, 0.2]  # right
    q[4] = [9.0, 0.0, 0.0, 0.0]  # a wall: masked, no arrow
    fig = grid_q_table(env, params, q, title="toy")
    ax = fig.axes[0]
    image = ax.images[0].get_array()
    assert image.shape == (3, 3) and image.mask[1, 1] and not image.mask[0, 0]
    assert image[0, 0] == 0.5 and image[0, 1] == pytest.approx(0.2)
    arrows = ax.collections[0]
    xy = {tuple(p) for p in arrows.get_offsets()}
    assert xy == {(0.0, 0.0), (1.0, 0.0)} and len(arrows.get_offsets()) == 3
    u, v = np.asarray(arrows.U), np.asarray(arrows.V)
    assert sorted(zip(u.round(2), v.round(2))) == [(0.0, 0.38), (0.38, 0.0), (0.38, 0.0)]  # down = +row
    assert {t.get_text() for t in ax.texts} == {"S", "G"}
    assert "max_a Q" in fig.axes[-1].get_ylabel()
    with pytest.raises(ValueError, match="q: shape"):
        grid_q_table(env, params, q[:4])


def test_grid_q_table_cell_neighbours_draws_the_row_seen_without_moving_obstacles():
    from jaxqnav.plotting import grid_q_table

    env, params = jq.make("TeleportGrid-10x10", observation="cell+neighbours")
    q = np.zeros((env.num_states, env.num_actions))
    q[0 * 16 + (1 | 4), 0] = 3.0  # corner (0, 0): up and left are off the grid
    q[0 * 16 + 0, 0] = -9.0       # a row the robot can never see there
    q[55 * 16 + 0, 0] = 2.0       # interior cell (5, 5): no neighbour bit
    fig = grid_q_table(env, params, q)
    image = fig.axes[0].images[0].get_array()
    assert image[0, 0] == 3.0 and image[5, 5] == 2.0


def test_no_bound_is_drawn_for_a_curve_with_track_memory(teleport):
    # the best epsilon-greedy success bounds agents that explore uniformly over all actions, not agents that
    # explore only off their track: their bound is left out, and the plot says why
    from jaxqnav.plotting import sensitivity

    env, params = teleport
    ds = jq.sweep(env, params, grid={"alpha": [0.1, 0.5], "track_memory": ["off", "avoid_revisits"]},
                  num_seeds=2, num_episodes=4, hp=jq.HParams(max_steps=10))
    fig = learning_curves(ds, "success", by="track_memory", bound={"off": 0.9, "avoid_revisits": 0.95})
    ax = fig.axes[0]
    assert [line.get_ydata()[0] for line in ax.lines if line.get_linestyle() == ":"] == [0.9]
    assert any("no epsilon-greedy bound with track memory" in t.get_text() for t in ax.texts)
    # selected on the other dim: a bound per value of by is dropped whole for the track-memory selection
    fig = learning_curves(ds, "success", by="alpha", select={"track_memory": "avoid_revisits"},
                          bound={0.1: 0.9, 0.5: 0.95})
    assert not [line for line in fig.axes[0].lines if line.get_linestyle() == ":"]
    fig = sensitivity(ds, "alpha", select={"track_memory": "avoid_revisits"}, bound=[0.9, 0.95], logx=False)
    assert not [line for line in fig.axes[0].lines if line.get_linestyle() == ":"]
    assert any("track memory" in t.get_text() for t in fig.axes[0].texts)
    fig = sensitivity(ds, "alpha", select={"track_memory": "off"}, bound=[0.9, 0.95], logx=False)
    assert len([line for line in fig.axes[0].lines if line.get_linestyle() == ":"]) == 1 and not fig.axes[0].texts
