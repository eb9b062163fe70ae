// The lane-parallel training loop of one group of JQ_W agents on a tabular MDP
// (jaxqnav/envs/tabular.py, TabularMDP; lanes = agents).
//
// Included by grid_qlearning.cc once per instruction set, after grid_qlearning_lanes.inc,
// whose primitives (the hash words, gathers, the epsilon-greedy choice, the Q-learning update,
// the metrics and the snapshots) it shares, inside the same namespace and `#pragma GCC target`
// region. Every lane's MDP is the batch's one MDP (Scratch::tab).

// tabular._sample: the state drawn from the distribution of row `row` of tab.cdf by `word`,
// argmax(cdf > u) with u = uniform_unit(word) * cdf[S - 1]. The row holds the running maxima
// m_j = max(cdf_0..cdf_j) of the JAX path's own jnp.cumsum (computed by it before the call),
// then cdf[S - 1]; the first j with cdf_j > u is the first j with m_j > u, which, m being
// non-decreasing, is the number of m_j <= u, found by a branchless binary search (log2 S
// gathers instead of S). None above u (only float rounding could do that): argmax's 0.
static JQ_INLINE VI sample_state(const float* cdf, int S, VI row, VU word) {
  const VI base = row * (S + 1);
  const VF u = uniform_unit(word) * gather_f(cdf, base + S);
  VI count = splat_i(0);  // every m_j with j < count is <= u
  int step = 1;
  while (2 * step <= S) step *= 2;
  for (; step >= 1; step /= 2) {
    const VI probe = count + step;
    const VI fits = probe <= splat_i(S);
    const VF m = gather_f(cdf, base + vmin_i(probe, splat_i(S)) - 1);
    count = (fits & (m <= u)) ? probe : count;
  }
  return count == splat_i(S) ? splat_i(0) : count;
}

// Runs JQ_W agents (lanes) of the MDP scratch.tab to the end of their episode limits, as
// run_group does on a grid: the same arguments (in.start, in.goal and the rewards of
// LaneInputs are unused; the MDP's own are in scratch.tab). NA: the number of actions.
template <int NA>
static void run_tabular_group(const Config& cfg, const LaneInputs& in, float* q, float* lag, int32_t* metrics,
                              Scratch& scratch) {
  const int S = cfg.num_states, A = NA, E = cfg.num_episodes;
  const int T = S * A;  // one table's entries
  const TabularTables& tab = *scratch.tab;
  const int start_row = S * A;  // tab.cdf's row of the start distribution
  VU ak0, ak1;
  VI limit, max_steps, lane_q;
  VF alpha, gamma, epsilon;
  for (int l = 0; l < JQ_W; ++l) {
    ak0[l] = in.key0[l];
    ak1[l] = in.key1[l];
    limit[l] = in.limit[l];
    max_steps[l] = in.max_steps[l];
    alpha[l] = in.alpha[l];
    gamma[l] = in.gamma[l];
    epsilon[l] = in.epsilon[l];
    lane_q[l] = l * T;
  }
  init_tables(cfg, in, q, T, ak0, ak1);

  // init_agent: TabularMDP.reset draws s_0 ~ start with word 0 of the episode key
  VU ek0, ek1;
  fold_words(ak0, ak1, splat_u(0), &ek0, &ek1);
  VI obs = sample_state(tab.cdf, S, splat_i(start_row), stream_word(ek0, ek1, 0));
  VI episode = splat_i(0), time = splat_i(0);
  VF ep_return = splat_f(0.0f);
  VI lane_eps;  // each lane's row of the epsilon table (cfg.eps_table)
  for (int l = 0; l < JQ_W; ++l) lane_eps[l] = l * E;
  if (cfg.eps_table) epsilon = gather_f(scratch.epsilon, lane_eps);
  VF qrow[NA];
  for (int a = 0; a < NA; ++a) qrow[a] = gather_f(q, lane_q + obs * A + a);

  const VI zero = splat_i(0);
  for (;;) {
    VI active = episode < limit;
    if (!any(active)) break;

    VI action = epsilon_greedy<NA>(qrow, ek0, ek1, time, epsilon);
    VU ev0, ev1;
    fold_words(ek0, ek1, (VU)(time + time), &ev0, &ev1);

    // TabularMDP.step: s' ~ transitions[s, a] with word 0 of the step key; the reward of
    // (s, a, s'); terminated = terminal[s'], success = goal[s'], never a collision
    VI time1 = time + 1;
    VI truncated = time1 >= max_steps;
    VI sa = obs * A + action;
    VI nobs = sample_state(tab.cdf, S, sa, stream_word(ev0, ev1, 0));
    VF reward = gather_f(tab.rewards, sa * S + nobs);
    VI flags = gather_i(tab.flags, nobs);
    VI terminated = (flags & 1) != zero;
    VI success = (flags & 2) != zero;

    VF next[NA];
    for (int a = 0; a < NA; ++a) next[a] = gather_f(q, lane_q + nobs * A + a);
    VF new_q = q_learning_update<NA>(cfg, q, lag, qrow, next, action, lane_q + sa, reward, terminated, active,
                                     alpha, gamma, episode);

    ep_return = ep_return + reward;
    VI done = terminated | truncated;
    record_episodes(metrics, E, active & done, episode, ep_return, time1, success, zero);
    // the row to act from next: Q(s', .) as gathered, with this update where s' == s
    VI same = nobs == obs;
    for (int a = 0; a < NA; ++a) qrow[a] = (same & (action == a)) ? new_q : next[a];
    if (any(done)) {
      VU nk0, nk1;
      fold_words(ak0, ak1, (VU)(episode + 1), &nk0, &nk1);
      time = done ? zero : time1;
      ep_return = done ? splat_f(0.0f) : ep_return;
      ek0 = done ? nk0 : ek0;
      ek1 = done ? nk1 : ek1;
      episode = episode - done;
      take_snapshots(scratch, q, lag, T, done & active, episode);  // Variant.snapshots
      if (cfg.eps_table)  // the next episode's epsilon (a finished lane keeps its last)
        epsilon = done ? gather_f(scratch.epsilon, lane_eps + vmin_i(episode, splat_i(E - 1))) : epsilon;
      // the automatic reset: s_0 ~ start with word 0 of the next episode's key
      VI fresh = sample_state(tab.cdf, S, splat_i(start_row), stream_word(nk0, nk1, 0));
      obs = done ? fresh : nobs;
      for (int a = 0; a < NA; ++a) qrow[a] = done ? gather_f(q, lane_q + obs * A + a) : qrow[a];
    } else {
      time = time1;
      obs = nobs;
    }
  }
}
