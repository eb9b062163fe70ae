"""A plain NumPy reference of the grid world and the Q-learning trainer.

Written for clarity, not speed: obstacles are explicit cell lists drawn with
NumPy's generator, collisions are membership tests, every agent of a batch
is stepped by the same straightforward code. It shares no code (and no
random stream) with jaxqnav, so agreement is statistical.
"""

from __future__ import annotations

import numpy as np

ACTIONS_4 = [(-1, 0), (1, 0), (0, -1), (0, 1)]
ACTIONS_8 = ACTIONS_4 + [(-1, -1), (-1, 1), (1, -1), (1, 1)]


class RefGrid:
    """One agent's grid world (teleport, static or wander obstacles)."""

    def __init__(self, height, width, n_obstacles, motion, connectivity=4, start=(0, 0), goal=None,
                 obstacle_map=None, reward_goal=1.0, reward_collision=-0.1, reward_step=-0.01,
                 reward_diagonal_step=None, move_probability=1.0, rng=None, diagonal_rule="corner_cutting"):
        self.h, self.w, self.k = height, width, n_obstacles
        self.motion = motion
        self.moves = ACTIONS_8 if connectivity == 8 else ACTIONS_4
        self.start = tuple(start)
        self.goal = tuple(goal) if goal is not None else (height - 1, width - 1)
        self.map = np.zeros((height, width), bool) if obstacle_map is None else np.asarray(obstacle_map, bool)
        self.r_goal, self.r_col, self.r_step = reward_goal, reward_collision, reward_step
        self.r_diag = reward_step * np.sqrt(2) if reward_diagonal_step is None else reward_diagonal_step
        self.p_move = move_probability
        self.rng = rng if rng is not None else np.random.default_rng()
        self.corner_cutting = diagonal_rule == "corner_cutting"

    def _free_cells(self, robot):
        return [(r, c) for r in range(self.h) for c in range(self.w) if (r, c) != robot and (r, c) != self.goal]

    def _draw_teleport(self, robot):
        # Independent uniform draws among the cells other than robot and goal
        # (two obstacles may share a cell), by rejection.
        out = []
        while len(out) < self.k:
            cell = divmod(int(self.rng.integers(self.h * self.w)), self.w)
            if cell != robot and cell != self.goal:
                out.append(cell)
        return out

    def reset(self):
        self.robot = self.start
        if self.motion == "teleport":
            self.obstacles = self._draw_teleport(self.robot)
        elif self.motion == "wander":
            cells = self._free_cells(self.robot)
            idx = self.rng.choice(len(cells), size=self.k, replace=False)
            self.obstacles = [cells[i] for i in idx]
        else:
            self.obstacles = []
        return self.robot

    def blocked(self, cell):
        r, c = cell
        if not (0 <= r < self.h and 0 <= c < self.w):
            return True
        if self.map[r, c]:
            return True
        return cell in self.obstacles

    def step(self, action):
        dr, dc = self.moves[action]
        target = (self.robot[0] + dr, self.robot[1] + dc)
        collision = self.blocked(target)
        if dr and dc and not self.corner_cutting:  # also both cells the diagonal passes
            collision = collision or self.blocked((self.robot[0] + dr, self.robot[1])) or \
                self.blocked((self.robot[0], self.robot[1] + dc))
        if not collision:
            self.robot = target
        success = self.robot == self.goal
        if collision:
            reward = self.r_col
        else:
            reward = (self.r_diag if action >= 4 else self.r_step) + (self.r_goal if success else 0.0)
        terminated = success or (collision and self.motion == "wander")
        if self.motion == "teleport" and self.rng.random() < self.p_move:
            self.obstacles = self._draw_teleport(self.robot)
        elif self.motion == "wander":
            for i in range(self.k):
                if self.rng.random() >= self.p_move:
                    continue
                r, c = self.obstacles[i]
                options = []
                for dr, dc in ACTIONS_4:
                    cell = (r + dr, c + dc)
                    if (0 <= cell[0] < self.h and 0 <= cell[1] < self.w and cell != self.robot
                            and cell != self.goal and cell not in self.obstacles):
                        options.append(cell)
                if options:
                    self.obstacles[i] = options[self.rng.integers(len(options))]
        return self.robot, reward, terminated, collision, success


def ref_train(env: RefGrid, num_episodes, alpha, gamma, epsilon, max_steps, rng):
    """Tabular Q-learning with epsilon-greedy (ties broken at random).

    Returns ``(q, q_mean, metrics)`` with ``q_mean`` the mean of the tables
    saved after each episode, computed directly.
    """
    n_states = env.h * env.w
    n_actions = len(env.moves)
    q = np.zeros((n_states, n_actions))
    q_sum = np.zeros_like(q)
    metrics = {k: np.zeros(num_episodes) for k in ("return", "length", "success", "collisions")}
    for e in range(num_episodes):
        cell = env.reset()
        s = cell[0] * env.w + cell[1]
        ret = 0.0
        collisions = 0
        for t in range(1, max_steps + 1):
            if rng.random() < epsilon:
                a = int(rng.integers(n_actions))
            else:
                best = np.flatnonzero(q[s] == q[s].max())
                a = int(rng.choice(best))
            cell, r, terminated, collision, success = env.step(a)
            s2 = cell[0] * env.w + cell[1]
            target = r + (0.0 if terminated else gamma * q[s2].max())
            q[s, a] += alpha * (target - q[s, a])
            ret += r
            collisions += collision
            s = s2
            if terminated or t == max_steps:
                break
        q_sum += q
        metrics["return"][e] = ret
        metrics["length"][e] = t
        metrics["success"][e] = success
        metrics["collisions"][e] = collisions
    return q, q_sum / num_episodes, metrics


def ref_train_batch(num_agents, height, width, n_obstacles, num_episodes, alpha, gamma, epsilon,
                    max_steps, rng, motion="teleport", start=(0, 0), goal=None, obstacle_map=None,
                    reward_goal=1.0, reward_collision=-0.1, reward_step=-0.01):
    """``num_agents`` independent runs of ``ref_train`` (4 actions, teleport or
    static obstacles), stepped side by side in NumPy arrays for speed.

    Returns dict of per-episode arrays ``[num_agents, num_episodes]``.
    """
    b, h, w, k = num_agents, height, width, n_obstacles
    goal = (h - 1, w - 1) if goal is None else tuple(goal)
    g = goal[0] * w + goal[1]
    s0 = start[0] * w + start[1]
    omap = np.zeros(h * w, bool) if obstacle_map is None else np.asarray(obstacle_map, bool).ravel()
    moves = np.array(ACTIONS_4)
    q = np.zeros((b, h * w, 4))
    agents = np.arange(b)

    def draw(robot):
        obs = rng.integers(h * w, size=(b, k))
        bad = (obs == robot[:, None]) | (obs == g)
        while bad.any():
            obs[bad] = rng.integers(h * w, size=int(bad.sum()))
            bad = (obs == robot[:, None]) | (obs == g)
        return obs

    pos = np.full(b, s0)
    obstacles = draw(pos) if motion == "teleport" else np.zeros((b, 0), int)
    episode = np.zeros(b, int)
    t = np.zeros(b, int)
    ret = np.zeros(b)
    col = np.zeros(b, int)
    out = {k_: np.zeros((b, num_episodes)) for k_ in ("return", "length", "success", "collisions")}
    while (episode < num_episodes).any():
        active = episode < num_episodes
        qs = q[agents, pos]
        ties = qs == qs.max(axis=1, keepdims=True)
        greedy = np.argmax(np.where(ties, rng.random((b, 4)), -1.0), axis=1)
        a = np.where(rng.random(b) < epsilon, rng.integers(4, size=b), greedy)
        r = pos // w + moves[a, 0]
        c = pos % w + moves[a, 1]
        off = (r < 0) | (r >= h) | (c < 0) | (c >= w)
        target = np.clip(r, 0, h - 1) * w + np.clip(c, 0, w - 1)
        hit = (obstacles == target[:, None]).any(axis=1) | omap[target]
        collision = off | hit
        new = np.where(collision, pos, target)
        success = new == g
        reward = np.where(collision, reward_collision, reward_step + np.where(success, reward_goal, 0.0))
        boot = np.where(success, 0.0, gamma * q[agents, new].max(axis=1))
        upd = alpha * (reward + boot - q[agents, pos, a])
        q[agents[active], pos[active], a[active]] += upd[active]
        t = t + 1
        ret = ret + reward
        col = col + collision
        done = success | (t >= max_steps)
        fin = active & done
        for name, value in (("return", ret), ("length", t), ("success", success), ("collisions", col)):
            out[name][agents[fin], episode[fin]] = value[fin]
        episode = episode + fin
        pos = np.where(done, s0, new)
        t = np.where(done, 0, t)
        ret = np.where(done, 0.0, ret)
        col = np.where(done, 0, col)
        if motion == "teleport":
            obstacles = draw(pos)
    return out
