"""Plain NumPy references: the grid world, Q-learning, Watkins' Q(lambda), the
samplers, the schedules and the hash32 stream.

Written for clarity, not speed: obstacles are explicit cell lists drawn with
NumPy's generator, collisions are membership tests, every agent of a batch
is stepped by the same straightforward code. Nothing here imports jaxqnav.
Where the references draw from NumPy's generator, agreement with jaxqnav is
statistical; where a test needs jaxqnav's own random words (the trainer
checked step for step on a static map), they are drawn with the NumPy
transcription of hash32 below, itself checked against jaxqnav.rng.
"""

from __future__ import annotations

import numpy as np

ACTIONS_4 = [(-1, 0), (1, 0), (0, -1), (0, 1)]
ACTIONS_8 = ACTIONS_4 + [(-1, -1), (-1, 1), (1, -1), (1, 1)]


class RefGrid:
    """One agent's grid world (teleport, static or wander obstacles).

    ``overlap``: teleport obstacles drawn independently (True) or as distinct
    cells (False). ``wander_rule``: ``"von_neumann"`` (the robot moves, then
    each obstacle steps to a free 4-neighbour) or ``"minigrid"``, a line-by-
    line transcription of MiniGrid's ``DynamicObstaclesEnv.step`` with its
    ``place_obj`` rejection sampling on a grid with a wall ring.
    """

    def __init__(self, height, width, n_obstacles, motion, connectivity=4, start=(0, 0), goal=None,
                 obstacle_map=None, reward_goal=1.0, reward_collision=-0.1, reward_step=-0.01,
                 reward_diagonal_step=None, move_probability=1.0, rng=None, overlap=False,
                 wander_rule="minigrid", diagonal_rule="corner_cutting"):
        self.overlap = overlap
        self.wander_rule = wander_rule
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
        # Uniform draws among the cells other than robot and goal, by
        # rejection: independent (two obstacles may share a cell) or, without
        # overlap, each new one also rejected on a cell already taken.
        out = []
        while len(out) < self.k:
            cell = divmod(int(self.rng.integers(self.h * self.w)), self.w)
            if cell != robot and cell != self.goal and (self.overlap or cell not in out):
                out.append(cell)
        return out

    def _minigrid_place(self, i):
        """MiniGrid's ``place_obj(obstacle, top=pos - (1, 1), size=(3, 3),
        max_tries=100)`` on the grid padded with a wall ring (padded
        coordinates = ours + 1): uniform tries in the clipped 3x3 box, a try
        rejected on a wall, an object (obstacles, the goal, the obstacle
        itself) or the agent; after 101 rejected tries it gives up (stays)."""
        hp, wp = self.h + 2, self.w + 2
        r, c = self.obstacles[i][0] + 1, self.obstacles[i][1] + 1
        top = (max(r - 1, 0), max(c - 1, 0))
        tries = 0
        while True:
            if tries > 100:
                return
            tries += 1
            pos = (int(self.rng.integers(top[0], min(top[0] + 3, hp))),
                   int(self.rng.integers(top[1], min(top[1] + 3, wp))))
            cell = (pos[0] - 1, pos[1] - 1)
            wall = not (0 <= cell[0] < self.h and 0 <= cell[1] < self.w)
            if wall or cell in self.obstacles or cell == self.goal:
                continue
            if cell == self.robot:
                continue
            break
        self.obstacles[i] = cell

    def _minigrid_step(self, action):
        dr, dc = self.moves[action]
        target = (self.robot[0] + dr, self.robot[1] + dc)
        not_clear = self.blocked(target)  # the cell in front, before the obstacles move
        for i in range(self.k):
            if self.rng.random() < self.p_move:
                self._minigrid_place(i)
        if not self.blocked(target):  # forward: into the cell if it is free now
            self.robot = target
        success = self.robot == self.goal
        return self.robot, self._reward(action, not_clear, success), success or not_clear, not_clear, success

    def _reward(self, action, collision, success):
        """``r_col`` on a collision, else the move's step reward (plus ``r_goal``)."""
        if collision:
            return self.r_col
        return (self.r_diag if action >= 4 else self.r_step) + (self.r_goal if success else 0.0)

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
        if self.motion == "wander" and self.wander_rule == "minigrid":
            return self._minigrid_step(action)
        dr, dc = self.moves[action]
        target = (self.robot[0] + dr, self.robot[1] + dc)
        collision = self.blocked(target)
        if dr and dc and not self.corner_cutting:  # also both cells the diagonal passes
            collision = collision or self.blocked((self.robot[0] + dr, self.robot[1])) or \
                self.blocked((self.robot[0], self.robot[1] + dc))
        if not collision:
            self.robot = target
        success = self.robot == self.goal
        reward = self._reward(action, collision, success)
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


# --------------------------------------------------------------- hash32 in NumPy
# An independent transcription of the stream construction documented in
# jaxqnav.rng (uint64 arithmetic, masked to 32 bits), so that the references
# below can draw exactly the random words jaxqnav's trainer draws.
_M32 = np.uint64(0xFFFFFFFF)
_WEYL, _FOLD_MUL, _FOLD_SALT, _CHILD_SALT = 0x9E3779B9, 0x85EBCA77, 0x27D4EB2F, 0x165667B1


def np_mix32(x):
    """lowbias32 (C. Wellons): xorshift 16, * 0x21F0AAAD, xorshift 15, * 0x735A2D97, xorshift 15."""
    x = np.asarray(x, np.uint64) & _M32
    x ^= x >> np.uint64(16)
    x = (x * np.uint64(0x21F0AAAD)) & _M32
    x ^= x >> np.uint64(15)
    x = (x * np.uint64(0x735A2D97)) & _M32
    x ^= x >> np.uint64(15)
    return x


def np_keyed_mix32(x, k):
    """Wellons' triple32 with ``k`` XORed in after the first multiply."""
    x = np.asarray(x, np.uint64) & _M32
    for shift, mult in ((17, 0xED5AD4BB), (11, 0xAC4C1B51), (15, 0x31848BAB)):
        x ^= x >> np.uint64(shift)
        x = (x * np.uint64(mult)) & _M32
        if mult == 0xED5AD4BB:
            x ^= np.asarray(k, np.uint64) & _M32
    x ^= x >> np.uint64(14)
    return x


def np_fold(k0, k1, data):
    """fold_in on a key's two words: t = mix32(k1 ^ (d * M + C1)), a = mix32(k0 + t), b = mix32(t ^ a ^ C2)."""
    d = np.asarray(data, np.uint64) & _M32
    t = np_mix32(np.asarray(k1, np.uint64) ^ ((d * np.uint64(_FOLD_MUL) + np.uint64(_FOLD_SALT)) & _M32))
    a = np_mix32((np.asarray(k0, np.uint64) + t) & _M32)
    b = np_mix32(t ^ a ^ np.uint64(_CHILD_SALT))
    return a, b


def np_words(k0, k1, n, start=0):
    """Words start..start+n-1 of a key's stream: keyed_mix32(k0 + i * W, k1), uint64 [n]."""
    i = np.arange(start, start + n, dtype=np.uint64)
    return np_keyed_mix32((np.uint64(k0) + i * np.uint64(_WEYL)) & _M32, k1)


def np_unit(word) -> np.float32:
    """A word as a float32 in [0, 1) on a grid of 2**-24: (w >> 8) * 2**-24."""
    return np.float32((int(word) >> 8) * 2.0**-24)


def np_index(word, n) -> int:
    """A word as an index in [0, n): floor(w * n / 2**32)."""
    return (int(word) * int(n)) >> 32


# ------------------------------------------------------------ samplers in NumPy
def np_epsilon_greedy(words, q_values, epsilon) -> int:
    """With probability epsilon (word 0) any action, else a greedy one, chosen
    by word 1 among the candidates in index order."""
    q = np.asarray(q_values, np.float32)
    explore = np_unit(words[0]) < np.float32(epsilon)
    candidates = np.arange(len(q)) if explore else np.flatnonzero(q == q.max())
    return int(candidates[np_index(words[1], len(candidates))])


def np_boltzmann(word, q_values, temperature):
    """Softmax sampling by inversion: weights exp((q - max q) / tau) (the best
    exactly 1), u = unit(word) * total, the first action whose running sum
    exceeds u. Returns ``(action, margin)``: margin is the smallest distance
    from u to a running sum, relative to the total (float32 rounding of exp
    may move an action's boundary by about 1e-7 of the total)."""
    q = np.asarray(q_values, np.float32)
    best = q.max()
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        weights = np.where(q == best, np.float32(1.0), np.exp((q - best) / np.float32(temperature))).astype(np.float32)
    cumulative = np.cumsum(weights, dtype=np.float32)
    u = np_unit(word) * cumulative[-1]
    above = np.flatnonzero(u < cumulative)
    action = int(above[0]) if len(above) else len(q) - 1
    return action, float(np.min(np.abs(cumulative - u)) / cumulative[-1])


def np_schedule(kind, init, end, decay, decay_episodes, count) -> float:
    """constant: init; exponential: max(end, init * decay**count); linear:
    init + (end - init) * min(count / decay_episodes, 1)."""
    if kind == "constant":
        return float(init)
    if kind == "exponential":
        return max(float(end), float(init) * float(decay) ** count)
    if kind == "linear":
        return float(init) + (float(end) - float(init)) * min(count / float(decay_episodes), 1.0)
    raise ValueError(kind)


def np_exploration_values(exploration, epsilon, temperature, schedule, e):
    """``(epsilon, temperature)`` at episode ``e``: the schedule ``(kind, end,
    decay, decay_episodes)`` applied to the exploration kind's own value."""
    kind, end, decay, decay_episodes = schedule
    if exploration == "epsilon_greedy":
        return np_schedule(kind, epsilon, end, decay, decay_episodes, e), temperature
    return epsilon, np_schedule(kind, temperature, end, decay, decay_episodes, e)


def np_behaviour_action(episode_key, t, row, exploration, epsilon, temperature) -> int:
    """The action at step ``t`` of the episode with key ``episode_key``: words
    0-1 of ``fold(episode_key, 2t + 1)``, epsilon-greedy or Boltzmann."""
    words = np_words(*np_fold(*episode_key, 2 * t + 1), 2)
    if exploration == "epsilon_greedy":
        return np_epsilon_greedy(words, row, np.float32(epsilon))
    return np_boltzmann(words[1], row, np.float32(temperature))[0]


# --------------------------------------------------------- Watkins' Q(lambda)
def watkins_q_lambda(env: RefGrid, key_words, num_episodes, *, alpha, gamma, lam, max_steps, exploration,
                     epsilon=0.1, temperature=1.0, schedule=("constant", None, None, None), traces="replacing",
                     cut=True, choose_before_update=False, decay="gamma_lambda", reset="episode", q_init=0.0):
    """Sutton & Barto (1998), Figure 7.14, "Tabular version of Watkins's Q(lambda)", written out::

        Initialize Q(s, a) = 0 and e(s, a) = 0 for all s, a
        Repeat (for each episode):
            Initialize s, a
            Repeat (for each step of episode):
                Take action a, observe r, s'
                Choose a' from s' using policy derived from Q (e.g., epsilon-greedy)
                a* <- argmax_b Q(s', b) (if a' ties for the max, then a* <- a')
                delta <- r + gamma Q(s', a*) - Q(s, a)      (Q(terminal, .) = 0)
                e(s, a) <- e(s, a) + 1                     (replacing traces: <- 1)
                For all s, a:
                    Q(s, a) <- Q(s, a) + alpha delta e(s, a)
                    If a' = a*, then e(s, a) <- gamma lambda e(s, a)
                                else e(s, a) <- 0
                s <- s'; a <- a'
            until s is terminal (or the horizon: max_steps steps)

    ``lam = 0`` is one-step Q-learning. Options: ``traces`` replacing or
    accumulating; ``cut=False`` never cuts (seed 000's form); ``decay``
    ``"lambda"`` multiplies the traces by lambda alone (seed 000's e <- 1 at
    lambda 1); ``reset="never"`` sets e = 0 once, before the first episode
    (seed 000's Step 1), instead of at every episode (the traces carried
    into an episode then decay, or are cut, at its first step, as after any
    step); ``q_init`` the
    initial value of every entry;
    ``choose_before_update``: True chooses ``a'`` from Q before this step's
    update, as the box is printed; False chooses it after the update, as
    one-step Q-learning's box (Figure 6.12) chooses every action, and as
    jaxqnav does (so that its lambda = 0 is exactly one-step Q-learning).
    The two orders differ only when the update touched ``Q(s', .)``.

    Randomness is jaxqnav's key layout, drawn with the NumPy hash32 above:
    agent key ``key_words``; episode ``e`` key ``E = fold(agent, e)``; the
    action at step ``t`` from words 0-1 of ``fold(E, 2t + 1)`` (the
    environment is static: it draws nothing). ``schedule``: ``(kind, end,
    decay, decay_episodes)`` of epsilon or the temperature, per episode.

    Returns:
      ``(q, lengths, returns)``: float32 ``[S, A]``, episode lengths and returns.
    """
    n_states, n_actions = env.h * env.w, len(env.moves)
    q = np.full((n_states, n_actions), np.float32(q_init), np.float32)
    f32 = np.float32
    trace_decay = f32(lam) if decay == "lambda" else f32(gamma * lam)
    lengths, returns = [], []
    trace = np.zeros_like(q)

    def choose(s, row, e, t):
        return np_behaviour_action(episode_key, t, row, exploration,
                                   *np_exploration_values(exploration, epsilon, temperature, schedule, e))

    for e in range(num_episodes):
        episode_key = np_fold(*key_words, e)
        if reset == "episode":
            trace = np.zeros_like(q)
        cell = env.reset()
        s = cell[0] * env.w + cell[1]
        a = choose(s, q[s], e, 0)
        if reset == "never" and e > 0:
            # the traces carried over decay (or are cut) at the new episode's
            # first step, now that the action taken after them is known
            greedy = q[s, a] == q[s].max()
            trace = trace * trace_decay if (greedy or not cut) else np.zeros_like(trace)
        t, ret = 0, f32(0.0)
        while True:
            cell, r, terminated, _, _ = env.step(a)
            s2 = cell[0] * env.w + cell[1]
            t += 1
            ret = f32(ret + f32(r))
            last = terminated or t >= max_steps
            if choose_before_update and not last:
                a2 = choose(s2, q[s2].copy(), e, t)
                greedy = q[s2, a2] == q[s2].max()
            delta = f32(f32(r) + (f32(0.0) if terminated else f32(gamma) * q[s2].max()) - q[s, a])
            trace[s, a] = f32(1.0) if traces == "replacing" else trace[s, a] + f32(1.0)
            q = (q + f32(alpha) * (delta * trace)).astype(np.float32)
            if last:
                break
            if not choose_before_update:
                a2 = choose(s2, q[s2], e, t)
                greedy = q[s2, a2] == q[s2].max()
            trace = trace * trace_decay if (greedy or not cut) else np.zeros_like(trace)
            s, a = s2, a2
        lengths.append(t)
        returns.append(float(ret))
    return q, np.array(lengths), np.array(returns, np.float32)


def ref_train_batch(num_agents, height, width, n_obstacles, num_episodes, alpha, gamma, epsilon,
                    max_steps, rng, motion="teleport", start=(0, 0), goal=None, obstacle_map=None,
                    reward_goal=1.0, reward_collision=-0.1, reward_step=-0.01, overlap=False):
    """``num_agents`` independent runs of one-step Q-learning with epsilon-greedy
    (ties broken at random; 4 actions, teleport or static obstacles), stepped
    side by side in NumPy arrays for speed.
    Teleport layouts: K independent draws (``overlap``) or K distinct cells
    (the first K of a random ordering of the allowed cells).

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
        if not overlap:
            keys = rng.random((b, h * w))
            keys[agents, robot] = np.inf
            keys[:, g] = np.inf
            return np.argsort(keys, axis=1)[:, :k]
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


# ------------------------------------------------- tabular MDPs and one-step rules
class RefTabular:
    """A finite MDP given by its arrays, stepped in NumPy with jaxqnav's
    random words (so a reference learner can be compared step for step):
    episode ``e`` (the ``e``-th reset) draws its first state with word 0 of
    ``E = fold(agent, e)``, step ``t`` draws ``s'`` with word 0 of
    ``fold(E, 2t)``, both by inverse CDF on ``unit(word) * total``.

    The interface is :class:`RefGrid`'s (``reset() -> cell``, ``step(a) ->
    (cell, r, terminated, truncated, info)``, ``h``, ``w``, ``moves``), with a
    state ``s`` as the cell ``(0, s)``, so :func:`watkins_q_lambda` runs on it.
    """

    def __init__(self, transitions, rewards, start, terminal, key_words, goal=None):
        self.p = np.asarray(transitions, np.float32)
        self.r = np.asarray(rewards, np.float32)
        self.start = np.asarray(start, np.float32)
        self.terminal = np.asarray(terminal, bool)
        self.goal = self.terminal if goal is None else np.asarray(goal, bool)
        self.h, self.w = 1, self.p.shape[0]
        self.moves = list(range(self.p.shape[1]))
        self.key_words = key_words
        self.episode = -1

    @staticmethod
    def _sample(word, probabilities):
        cdf = np.cumsum(probabilities, dtype=np.float32)
        u = np.float32(np_unit(word) * cdf[-1])
        return int(np.flatnonzero(cdf > u)[0])

    def reset(self):
        self.episode += 1
        self.episode_key = np_fold(*self.key_words, self.episode)
        self.t = 0
        self.s = self._sample(np_words(*self.episode_key, 1)[0], self.start)
        return (0, self.s)

    def step(self, a):
        word = np_words(*np_fold(*self.episode_key, 2 * self.t), 1)[0]
        s2 = self._sample(word, self.p[self.s, a])
        r = self.r[self.s, a, s2]
        self.s, self.t = s2, self.t + 1
        return (0, s2), float(r), bool(self.terminal[s2]), False, {"success": bool(self.goal[s2])}


def np_policy_probabilities(q_values, exploration, epsilon, temperature):
    """The behaviour policy's probabilities: epsilon / A + (1 - epsilon) on the
    greedy actions shared equally; or the softmax at ``temperature`` (the best
    action's weight exactly 1)."""
    q = np.asarray(q_values, np.float32)
    if exploration == "epsilon_greedy":
        ties = (q == q.max()).astype(np.float32)
        return (np.float32(epsilon) / np.float32(len(q)) + (np.float32(1.0) - np.float32(epsilon)) * ties / ties.sum()
                ).astype(np.float32)
    with np.errstate(over="ignore", divide="ignore", invalid="ignore"):
        weights = np.where(q == q.max(), np.float32(1.0), np.exp((q - q.max()) / np.float32(temperature)))
    weights = weights.astype(np.float32)
    return (weights / weights.sum()).astype(np.float32)


def one_step_td(env, key_words, num_episodes, *, rule, alpha, gamma, max_steps, exploration="epsilon_greedy",
                epsilon=0.1, temperature=1.0, schedule=("constant", None, None, None), q_init=0.0):
    """One-step Q-learning, SARSA or expected SARSA, as Sutton & Barto (2018)
    print them (sections 6.4-6.6), written out::

        Initialize Q(s, a) = q_init for all s, a
        Loop for each episode:
            Initialize S; choose A from S using the policy derived from Q
            Loop for each step of the episode:
                Take action A, observe R, S'
                q_learning:      target = R + gamma max_a Q(S', a)
                sarsa:           choose A' from S' (policy from Q); target = R + gamma Q(S', A')
                expected_sarsa:  target = R + gamma sum_a pi(a | S') Q(S', a)
                (target = R when S' is terminal)
                Q(S, A) <- Q(S, A) + alpha [target - Q(S, A)]
                S <- S'; A <- A' (sarsa) or choose A from S' (the others)
            until S is terminal or max_steps steps were taken

    A time-limit cut still bootstraps (the episode ends, the state is not
    terminal). Randomness is jaxqnav's key layout, with the NumPy hash32
    above: the action at step ``t`` of episode ``e`` from words 0-1 of
    ``fold(fold(agent, e), 2t + 1)`` (SARSA's ``A'`` after the last step
    of an episode is drawn with the words of step ``t + 1``, never taken).

    Returns:
      ``(q, lengths, returns, successes)``.
    """
    n_states, n_actions = env.h * env.w, len(env.moves)
    q = np.full((n_states, n_actions), np.float32(q_init), np.float32)
    f32 = np.float32
    lengths, returns, successes = [], [], []

    def params_of(e):
        return np_exploration_values(exploration, epsilon, temperature, schedule, e)

    def choose(row, e, t):
        return np_behaviour_action(episode_key, t, row, exploration, *params_of(e))

    for e in range(num_episodes):
        episode_key = np_fold(*key_words, e)
        cell = env.reset()
        s = cell[0] * env.w + cell[1]
        a = choose(q[s], e, 0)
        t, ret = 0, f32(0.0)
        while True:
            cell, r, terminated, _, info = env.step(a)
            s2 = cell[0] * env.w + cell[1]
            t += 1
            ret = f32(ret + f32(r))
            if rule == "q_learning":
                boot = q[s2].max()
            elif rule == "sarsa":
                a2 = choose(q[s2].copy(), e, t)
                boot = q[s2, a2]
            elif rule == "expected_sarsa":
                eps, tau = params_of(e)
                boot = np.sum(np_policy_probabilities(q[s2], exploration, eps, tau) * q[s2], dtype=np.float32)
            else:
                raise ValueError(rule)
            target = f32(f32(r) + (f32(0.0) if terminated else f32(gamma) * f32(boot)))
            q[s, a] = f32(q[s, a] + f32(alpha) * f32(target - q[s, a]))
            if terminated or t >= max_steps:
                break
            if rule != "sarsa":
                a2 = choose(q[s2], e, t)
            s, a = s2, a2
        lengths.append(t)
        returns.append(float(ret))
        successes.append(bool(info.get("success", False)) if isinstance(info, dict) else False)
    return q, np.array(lengths), np.array(returns, np.float32), np.array(successes)
