"""The numba peer of the throughput benchmark: the same work as jaxqnav's trainer, written as the
fastest plain compiled loop we could make (one agent per ``prange`` iteration).

Work per agent-step, as in ``TeleportGrid-HxW`` (``jaxqnav.make("TeleportGrid-10x10")`` and the
larger worlds of the benchmark): epsilon-greedy action selection with uniform random
tie-breaking among the maximal Q-values (the exploratory action uniform over all actions), a move
up/down/left/right, a collision when the target is off the grid or holds an obstacle (the robot
stays, reward -0.1), otherwise reward -0.01 (+1 on reaching the goal, which ends the episode); one
Q-learning update; the episode also ends after T steps; then the robot restarts at the start
cell. Obstacles: the K obstacles of the step are drawn independently and uniformly among the
``H*W - 2`` cells other than the robot's and the goal (``obstacles="full"``), only "is the
target blocked" is drawn with its exact probability (``obstacles="marginal"``), or K *distinct*
cells are drawn (``obstacles="distinct"``, R. Floyd's algorithm over a bitset, the full simulation
of ``obstacle_overlap=False``). Per episode the peer records the same four metrics as jaxqnav
(return, length, success, collisions).

What makes it fast (each a choice a careful C programmer would make):

* a per-agent xoroshiro128+ generator (D. Blackman and S. Vigna, 2018; parameters 24, 16, 37),
  each 64-bit output giving two 32-bit words;
* an obstacle is tested against the target cell's range of words (``(w - lo) < width``, the
  words that map to the target's index under multiply-shift), two integer operations per word
  instead of an index computation;
* obstacles are drawn only when the move could be blocked (the target on the grid and not the
  goal): the draws of the other steps cannot change anything;
* branch-free tie-breaking and maximum over the four actions (no data-dependent branches in the
  action choice).

``experiments/benchmark_throughput.py`` uses it and first compares its learning curves with
jaxqnav's (they must agree within sampling noise: same work, other random numbers); run this file
alone for a quick look at its rates.
"""

from __future__ import annotations

import numpy as np

A = 4
_M64 = (1 << 64) - 1


def _splitmix64(x: int) -> int:
    x = (x + 0x9E3779B97F4A7C15) & _M64
    z = x
    z = ((z ^ (z >> 30)) * 0xBF58476D1CE4E5B9) & _M64
    z = ((z ^ (z >> 27)) * 0x94D049BB133111EB) & _M64
    return (z ^ (z >> 31)) & _M64


def seeds(batch: int, seed: int = 12345) -> np.ndarray:
    """uint64 ``[batch, 2]`` xoroshiro128+ states, agent ``b`` seeded by splitmix64 of ``(seed, b)``."""
    out = np.empty((batch, 2), np.uint64)
    for b in range(batch):
        x = _splitmix64((seed << 32) ^ b)
        y = _splitmix64(x)
        out[b] = (x, y if (x | y) else 1)
    return out


def make_peer(height: int, width: int, n_obstacles: int, obstacles: str = "full"):
    """A compiled ``run(states, episodes, alpha, gamma, epsilon, horizon) -> metrics``.

    ``states`` are uint64 ``[B, 2]`` generator states (see :func:`seeds`); the result is a dict
    of ``[B, episodes]`` arrays ``return`` (float32), ``length``, ``success``, ``collisions``.
    Returns None when numba is missing.
    """
    try:
        import numba as nb
    except ImportError:
        return None
    if obstacles not in ("full", "marginal", "distinct"):
        raise ValueError(f"obstacles: 'full', 'marginal' or 'distinct', got {obstacles!r}")
    h, w, k = int(height), int(width), int(n_obstacles)
    cells = h * w
    goal = cells - 1
    n_free = cells - 2
    mode = ("full", "marginal", "distinct").index(obstacles)
    if obstacles == "distinct":
        p_block = k / n_free
    else:
        p_block = 1.0 - (1.0 - 1.0 / n_free) ** k
    block_threshold = np.uint64(min(int(round(p_block * 2**32)), 2**32 - 1))
    # word ranges of every index j: uniform_index(u, n) == j  <=>  lo[j] <= u < lo[j + 1]
    lo = np.array([-(-(j << 32) // n_free) for j in range(n_free + 1)], np.uint64)
    n_bitset = (n_free + 63) // 64
    u64 = np.uint64

    @nb.njit(inline="always")
    def rotl(x, r):
        return (x << u64(r)) | (x >> u64(64 - r))

    @nb.njit(parallel=True, fastmath=False, error_model="numpy", boundscheck=False)
    def run(states, episodes, alpha, gamma, epsilon, horizon):
        batch = states.shape[0]
        ret = np.zeros((batch, episodes), np.float32)
        length = np.zeros((batch, episodes), np.int32)
        success = np.zeros((batch, episodes), np.bool_)
        collisions = np.zeros((batch, episodes), np.int32)
        eps_threshold = u64(min(int(epsilon * 4294967296.0), 4294967295))
        alpha32 = np.float32(alpha)
        gamma32 = np.float32(gamma)
        for b in nb.prange(batch):
            s0 = states[b, 0]
            s1 = states[b, 1]
            q = np.zeros((cells, A), np.float32)
            bits = np.zeros(n_bitset, np.uint64)
            cell = 0
            t = 0
            e = 0
            ep_return = np.float32(0.0)
            ep_collisions = 0
            while e < episodes:
                # one 64-bit output: the exploration coin (high word) and the action word (low)
                r = s0 + s1
                s1 ^= s0
                s0 = rotl(s0, 24) ^ s1 ^ (s1 << u64(16))
                s1 = rotl(s1, 37)
                coin = r >> u64(32)
                word = r & u64(0xFFFFFFFF)
                q0 = q[cell, 0]
                q1 = q[cell, 1]
                q2 = q[cell, 2]
                q3 = q[cell, 3]
                m = max(max(q0, q1), max(q2, q3))
                explore = coin < eps_threshold
                t0 = explore | (q0 == m)
                t1 = explore | (q1 == m)
                t2 = explore | (q2 == m)
                t3 = explore | (q3 == m)
                n_ties = u64(t0) + u64(t1) + u64(t2) + u64(t3)
                pick = (word * n_ties) >> u64(32)
                # the pick-th True among t0..t3 (branch-free)
                c0 = u64(t0)
                c1 = c0 + u64(t1)
                c2 = c1 + u64(t2)
                action = (t0 & (pick == 0)) * 0 + (t1 & (pick == c0)) * 1 + (t2 & (pick == c1)) * 2 \
                    + (t3 & (pick == c2)) * 3
                row = cell // w
                col = cell - row * w
                dr = (action == 1) - (action == 0)
                dc = (action == 3) - (action == 2)
                nr = row + dr
                nc = col + dc
                off = (nr < 0) | (nr >= h) | (nc < 0) | (nc >= w)
                target = nr * w + nc
                blocked = off
                if not off and target != goal:
                    if mode == 1:
                        r = s0 + s1
                        s1 ^= s0
                        s0 = rotl(s0, 24) ^ s1 ^ (s1 << u64(16))
                        s1 = rotl(s1, 37)
                        blocked = (r >> u64(32)) < block_threshold
                    else:
                        a_lo = min(cell, goal)
                        a_hi = max(cell, goal)
                        jt = target - (target > a_lo) - (target > a_hi)
                        if mode == 0:
                            lo_t = lo[jt]
                            width_t = lo[jt + 1] - lo_t
                            hit = False
                            for i in range(0, k, 2):
                                r = s0 + s1
                                s1 ^= s0
                                s0 = rotl(s0, 24) ^ s1 ^ (s1 << u64(16))
                                s1 = rotl(s1, 37)
                                hit |= (((r >> u64(32)) - lo_t) & u64(0xFFFFFFFF)) < width_t
                                if i + 1 < k:
                                    hit |= (((r & u64(0xFFFFFFFF)) - lo_t) & u64(0xFFFFFFFF)) < width_t
                            blocked = hit
                        else:
                            # Floyd: for j = n-k .. n-1 take t uniform in [0, j]; if t is taken, take j
                            for j in range(n_free - k, n_free):
                                r = s0 + s1
                                s1 ^= s0
                                s0 = rotl(s0, 24) ^ s1 ^ (s1 << u64(16))
                                s1 = rotl(s1, 37)
                                pos = np.int64(((r >> u64(32)) * u64(j + 1)) >> u64(32))
                                taken = (bits[pos >> 6] >> u64(pos & 63)) & u64(1)
                                chosen = j if taken else pos
                                bits[chosen >> 6] |= u64(1) << u64(chosen & 63)
                            blocked = ((bits[jt >> 6] >> u64(jt & 63)) & u64(1)) != 0
                            for i in range(n_bitset):
                                bits[i] = u64(0)
                new_cell = cell if blocked else target
                terminal = new_cell == goal
                if blocked:
                    reward = np.float32(-0.1)
                elif terminal:
                    reward = np.float32(0.99)
                else:
                    reward = np.float32(-0.01)
                n0 = q[new_cell, 0]
                n1 = q[new_cell, 1]
                n2 = q[new_cell, 2]
                n3 = q[new_cell, 3]
                best_next = max(max(n0, n1), max(n2, n3))
                discount = np.float32(0.0) if terminal else gamma32
                q_sa = q[cell, action]
                q[cell, action] = q_sa + alpha32 * (reward + discount * best_next - q_sa)
                t += 1
                ep_return += reward
                ep_collisions += blocked
                cell = new_cell
                if terminal or t >= horizon:
                    ret[b, e] = ep_return
                    length[b, e] = t
                    success[b, e] = terminal
                    collisions[b, e] = ep_collisions
                    e += 1
                    cell = 0
                    t = 0
                    ep_return = np.float32(0.0)
                    ep_collisions = 0
        return ret, length, success, collisions

    def call(states, episodes, alpha=0.1, gamma=0.95, epsilon=0.1, horizon=100):
        r, n, s, c = run(np.ascontiguousarray(states, np.uint64), int(episodes), float(alpha), float(gamma),
                         float(epsilon), int(horizon))
        return {"return": r, "length": n, "success": s, "collisions": c}

    call(seeds(4), 2)  # compile
    return call


if __name__ == "__main__":
    import time

    for mode in ("full", "marginal", "distinct"):
        peer = make_peer(10, 10, 20, mode)
        st = seeds(8192)
        t0 = time.perf_counter()
        out = peer(st, 100)
        dt = time.perf_counter() - t0
        print(mode, f"{out['length'].sum() / dt / 1e6:.1f} M agent-steps/s",
              f"success {out['success'][:, -10:].mean():.3f}, length {out['length'][:, -10:].mean():.1f}")
