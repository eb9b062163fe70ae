// The lane-parallel training loop of one group of JQ_W agents (lanes = agents).
//
// Included by grid_qlearning.cc once per instruction set, inside a namespace and a
// `#pragma GCC target` region: JQ_W is the number of lanes (16 AVX-512, 8 AVX2, 4 portable),
// JQ_ISA_AVX512 / JQ_ISA_AVX2 select the gather/scatter/FMA primitives. Every operation below
// is an elementwise GCC vector-extension expression over the lanes, written to perform the
// same uint32 and float32 operations, in the same order, as the JAX path
// (jaxqnav/training.py _agent_step, jaxqnav/envs/grid.py, jaxqnav/rng.py,
// jaxqnav/learning/exploration.py); the comments name the JAX function each part mirrors.

typedef uint32_t VU __attribute__((vector_size(4 * JQ_W)));
typedef int32_t VI __attribute__((vector_size(4 * JQ_W)));
typedef float VF __attribute__((vector_size(4 * JQ_W)));

static JQ_INLINE VU splat_u(uint32_t x) { return (VU){} + x; }
static JQ_INLINE VI splat_i(int32_t x) { return (VI){} + x; }
static JQ_INLINE VF splat_f(float x) { return (VF){} + x; }

static JQ_INLINE bool any(VI m) {
#if defined(JQ_ISA_AVX512)
  return _mm512_test_epi32_mask((__m512i)m, (__m512i)m) != 0;
#elif defined(JQ_ISA_AVX2)
  return !_mm256_testz_si256((__m256i)m, (__m256i)m);
#else
  for (int l = 0; l < JQ_W; ++l)
    if (m[l]) return true;
  return false;
#endif
}

// ------------------------------------------------------------------------- rng.py
static JQ_INLINE VU mix32(VU x) {
  x = x ^ (x >> 16);
  x = x * 0x21F0AAADu;
  x = x ^ (x >> 15);
  x = x * 0x735A2D97u;
  x = x ^ (x >> 15);
  return x;
}

static JQ_INLINE VU keyed_mix32(VU x, VU k) {
  x = x ^ (x >> 17);
  x = x * 0xED5AD4BBu;
  x = x ^ k;
  x = x ^ (x >> 11);
  x = x * 0xAC4C1B51u;
  x = x ^ (x >> 15);
  x = x * 0x31848BABu;
  x = x ^ (x >> 14);
  return x;
}

static JQ_INLINE void fold_words(VU k0, VU k1, VU d, VU* a_out, VU* b_out) {
  VU t = mix32(k1 ^ (d * kFoldMul + kFoldSalt));
  VU a = mix32(k0 + t);
  *b_out = mix32(t ^ a ^ kChildSalt);
  *a_out = a;
}

static JQ_INLINE VU stream_word(VU k0, VU k1, uint32_t i) { return keyed_mix32(k0 + kWeyl * i, k1); }

static JQ_INLINE VI uniform_index(VU w, VU n) {
  VU high = (w >> 16) * n;
  VU low = ((w & 0xFFFFu) * n) >> 16;
  return (VI)((high + low) >> 16);
}

static JQ_INLINE VF uniform_unit(VU w) {
  return __builtin_convertvector((VI)(w >> 8), VF) * 5.9604644775390625e-08f;  // 2**-24
}

// ------------------------------------------------------- gathers, scatters, fma
static JQ_INLINE VF gather_f(const float* base, VI idx) {
#if defined(JQ_ISA_AVX512)
  return (VF)_mm512_i32gather_ps((__m512i)idx, base, 4);
#elif defined(JQ_ISA_AVX2)
  return (VF)_mm256_i32gather_ps(base, (__m256i)idx, 4);
#else
  VF out;
  for (int l = 0; l < JQ_W; ++l) out[l] = base[idx[l]];
  return out;
#endif
}

static JQ_INLINE VI gather_i(const int32_t* base, VI idx) {
#if defined(JQ_ISA_AVX512)
  return (VI)_mm512_i32gather_epi32((__m512i)idx, base, 4);
#elif defined(JQ_ISA_AVX2)
  return (VI)_mm256_i32gather_epi32(base, (__m256i)idx, 4);
#else
  VI out;
  for (int l = 0; l < JQ_W; ++l) out[l] = base[idx[l]];
  return out;
#endif
}

// The four action values of each lane's row: out[a][l] = base[idx[l] + a] (a row is 16
// contiguous bytes, A = 4). With AVX-512 the 16 rows are read with 16 128-bit loads and
// transposed in registers (4 two-source permutes and 4 128-bit shuffles), which is faster than
// four 16-element gathers; the values are the same.
static JQ_INLINE void load_rows4(const float* base, VI idx, VF out[4]) {
#if defined(JQ_ISA_AVX512)
  __m512 z[4];
  for (int g = 0; g < 4; ++g) {
    __m512 v = _mm512_castps128_ps512(_mm_loadu_ps(base + idx[4 * g]));
    v = _mm512_insertf32x4(v, _mm_loadu_ps(base + idx[4 * g + 1]), 1);
    v = _mm512_insertf32x4(v, _mm_loadu_ps(base + idx[4 * g + 2]), 2);
    z[g] = _mm512_insertf32x4(v, _mm_loadu_ps(base + idx[4 * g + 3]), 3);
  }
  // z[g][4 j + a] = row(4 g + j)[a]. Step 1: lo = actions 0, 1 of lanes 0-7 (or 8-15), as
  // [a0 of 8 lanes, a1 of 8 lanes]; hi = actions 2, 3 likewise.
  const __m512i lo_idx = _mm512_setr_epi32(0, 4, 8, 12, 16, 20, 24, 28, 1, 5, 9, 13, 17, 21, 25, 29);
  const __m512i hi_idx = _mm512_setr_epi32(2, 6, 10, 14, 18, 22, 26, 30, 3, 7, 11, 15, 19, 23, 27, 31);
  __m512 lo01 = _mm512_permutex2var_ps(z[0], lo_idx, z[1]), hi01 = _mm512_permutex2var_ps(z[0], hi_idx, z[1]);
  __m512 lo23 = _mm512_permutex2var_ps(z[2], lo_idx, z[3]), hi23 = _mm512_permutex2var_ps(z[2], hi_idx, z[3]);
  // Step 2: the first (or second) 256 bits of each, lanes 0-7 then 8-15.
  out[0] = (VF)_mm512_shuffle_f32x4(lo01, lo23, 0x44);
  out[1] = (VF)_mm512_shuffle_f32x4(lo01, lo23, 0xEE);
  out[2] = (VF)_mm512_shuffle_f32x4(hi01, hi23, 0x44);
  out[3] = (VF)_mm512_shuffle_f32x4(hi01, hi23, 0xEE);
#else
  for (int a = 0; a < 4; ++a) out[a] = gather_f(base, idx + a);
#endif
}

// The NA action values of each lane's row (the 4-action rows with load_rows4, else gathers).
template <int NA>
static JQ_INLINE void load_rows(const float* base, VI idx, VF (&out)[NA]) {
  if constexpr (NA == 4) {
    load_rows4(base, idx, out);
  } else {
    for (int a = 0; a < NA; ++a) out[a] = gather_f(base, idx + a);
  }
}

template <int NA>
static JQ_INLINE VF row_max(const VF (&v)[NA]) {
  VF best = v[0];
  for (int a = 1; a < NA; ++a) best = best > v[a] ? best : v[a];  // exact: the order does not matter
  return best;
}

// One store per active lane. (AVX-512's masked vscatterdps was 4-7 % slower per agent-step
// than these scalar stores on the AMD EPYC this was measured on: marginal mode, one core.)
static JQ_INLINE void scatter_f(float* base, VI idx, VF value, VI mask) {
  for (int l = 0; l < JQ_W; ++l)
    if (mask[l]) base[idx[l]] = value[l];
}

// a * b + c, rounded once (what XLA:CPU emits where it contracts a multiply-add)
static JQ_INLINE VF fmadd(VF a, VF b, VF c) {
#if defined(JQ_ISA_AVX512)
  return (VF)_mm512_fmadd_ps((__m512)a, (__m512)b, (__m512)c);
#elif defined(JQ_ISA_AVX2)
  return (VF)_mm256_fmadd_ps((__m256)a, (__m256)b, (__m256)c);
#else
  VF out;
  for (int l = 0; l < JQ_W; ++l) out[l] = std::fma(a[l], b[l], c[l]);
  return out;
#endif
}

static JQ_INLINE VF vmax(VF a, VF b) { return a > b ? a : b; }  // no NaN reaches here in practice
static JQ_INLINE VI vmin_i(VI a, VI b) { return a < b ? a : b; }
static JQ_INLINE VI vmax_i(VI a, VI b) { return a > b ? a : b; }

// ---------------------------------------------------------------- envs/grid.py
// Whether the teleport layout (key lk, anchor) has an obstacle on each cell tcs[m]: the
// layout's words are drawn once for the M cells.
template <int M>
static JQ_INLINE void layout_hits(const Config& cfg, const Scratch& scratch, const VI (&tcs)[M], VU lk0, VU lk1,
                                  VI anchor, VI goal, VI (&hit)[M]) {
  const int k = cfg.n_obstacles;
  const int n = cfg.height * cfg.width - 2;
  VI lo = vmin_i(anchor, goal), hi = vmax_i(anchor, goal);
  // the index of tc among the n cells other than lo and hi (in increasing order); the
  // layout's cells are exactly those n cells' images of the drawn indices
  VI j[M];
  for (int m = 0; m < M; ++m) {
    j[m] = tcs[m] + (tcs[m] > lo) + (tcs[m] > hi);  // masks are -1: tc - [tc > lo] - [tc > hi]
    hit[m] = splat_i(0);
  }
  if (!cfg.overlap) {
    // _distinct_cells: R. Floyd's algorithm on the K words of the layout key; draw i picks
    // t_i uniform in [0, n-K+i] and takes n-K+i instead when t_i was taken before. Whether
    // index x is among the K taken follows from the t_i alone, without building the set:
    // x is taken iff some t_i == x, or x = n-K+i* and t_{i*} was taken before draw i*
    // (then draw i* took x); the second case asks the same question of t_{i*} < x among the
    // draws before i*, so x walks down a chain of at most K links (usually 0-2). Same words,
    // same answer as the JAX path's K x K comparisons.
    VI t[kMaxDistinct];
#pragma GCC unroll 4
    for (int i = 0; i < k; ++i) t[i] = uniform_index(stream_word(lk0, lk1, i), splat_u(n - k + i + 1));
    VI lane;
    for (int l = 0; l < JQ_W; ++l) lane[l] = l;
    const VI first_late = splat_i(n - k);
    for (int m = 0; m < M; ++m) {
      // j is the cell's index only if the layout's map sends j back to the cell: it does
      // unless anchor == goal (the moved state of a step onto the goal, whose observation the
      // JAX path still computes), where one of n + 1 cells is nobody's image
      VI f = j[m] - (j[m] >= lo);  // masks are -1: the map j + [j >= lo], then + [. >= hi]
      f = f - (f >= hi);
      VI own = (tcs[m] != anchor) & (tcs[m] != goal) & (j[m] < splat_i(n)) & (f == tcs[m]);
      VI x = own ? j[m] : splat_i(-1);  // -1: never taken
      VI last = splat_i(k - 1);  // draws 0..last may have taken x
      VI live = splat_i(-1);
      for (bool first = true;; first = false) {
        VI found = splat_i(0);
        if (first) {  // every draw may have taken x
#pragma GCC unroll 4
          for (int i = 0; i < k; ++i) found = found | (t[i] == x);
        } else {
#pragma GCC unroll 4
          for (int i = 0; i < k; ++i) found = found | ((t[i] == x) & (splat_i(i) <= last));
        }
        hit[m] = hit[m] | (live & found);
        live = live & ~found & (x >= first_late);
        if (!any(live)) break;
        VI draw = live ? x - first_late : splat_i(0);
        VI next = gather_i((const int32_t*)t, draw * JQ_W + lane);
        x = live ? next : x;
        last = live ? draw - 1 : last;
      }
    }
  } else {
    // _layout_hits: the range of words that map to index j, tested against every word
    VU lower[M], width[M];
    for (int m = 0; m < M; ++m) {
      lower[m] = (VU)gather_i((const int32_t*)scratch.thresholds, j[m]);
      width[m] = (VU)gather_i((const int32_t*)scratch.thresholds, j[m] + 1) - lower[m];
    }
#pragma GCC unroll 4
    for (int i = 0; i < k; ++i) {
      VU w = stream_word(lk0, lk1, i);
      for (int m = 0; m < M; ++m) hit[m] = hit[m] | (VI)((w - lower[m]) < width[m]);
    }
  }
  for (int m = 0; m < M; ++m) hit[m] = hit[m] & (tcs[m] != anchor) & (tcs[m] != goal);
}

// Whether each (on-grid) cell tcs[m] holds an obstacle now: GridWorld._blocked_moves' test
// for one target (M = 1), or for a diagonal's target and the two orthogonal cells it passes
// (M = 3, diagonal_rule "no_corner_cutting"). The JAX path computes it for every action's
// target after each step and keeps the bitmask; only the chosen action's bit is ever read
// (observation "cell", no track memory), and the layout it reads (key, anchor) is still the
// state's at the next step, so the kernel tests the chosen action's cells there instead: the
// same words, the same answer. Marginal sampling has no layout (the step's word decides, in
// the caller): only the walls are tested here.
template <int M>
static JQ_INLINE void occupied(const Config& cfg, const Scratch& scratch, VI lane_map, const VI (&tcs)[M], VU lk0,
                               VU lk1, VI anchor, VI goal, VI (&out)[M]) {
  if (cfg.motion == kWander) {  // jnp.any(obstacles == target)
    const VI* w = (const VI*)scratch.wander;
    for (int m = 0; m < M; ++m) out[m] = splat_i(0);
    for (int i = 0; i < cfg.n_obstacles; ++i)
      for (int m = 0; m < M; ++m) out[m] = out[m] | (w[i] == tcs[m]);
    return;
  }
  if (cfg.motion == kStatic) {
    for (int m = 0; m < M; ++m) out[m] = gather_i(scratch.map, lane_map + tcs[m]) != 0;
    return;
  }
  if (cfg.sampling == kMarginal) {
    for (int m = 0; m < M; ++m) out[m] = splat_i(0);
  } else {
    layout_hits<M>(cfg, scratch, tcs, lk0, lk1, anchor, goal, out);
  }
  if (cfg.walls)  // GridSpec.walls: the fixed walls of obstacle_map beside the moving obstacles
    for (int m = 0; m < M; ++m) out[m] = out[m] | (gather_i(scratch.map, lane_map + tcs[m]) != 0);
}

// row and column of each lane's cell (exact: the quotient in double precision, truncated)
typedef double VD __attribute__((vector_size(8 * JQ_W)));
static JQ_INLINE void row_col(VI cell, int width, VI* row, VI* col) {
  *row = __builtin_convertvector(__builtin_convertvector(cell, VD) / (double)width, VI);
  *col = cell - *row * width;
}

// GridWorld._distinct_cells materialised: the K distinct cells R. Floyd's algorithm draws from
// the words of key (k0, k1), other than the cells lo, hi (the wander obstacles' start).
static JQ_INLINE void floyd_cells(const Config& cfg, VU k0, VU k1, VI start, VI goal, VI* cells) {
  const int k = cfg.n_obstacles, n = cfg.height * cfg.width - 2;
  const VI lo = vmin_i(start, goal), hi = vmax_i(start, goal);
  for (int i = 0; i < k; ++i) {
    const int j = n - k + i;
    VI t = uniform_index(stream_word(k0, k1, i), splat_u(j + 1));
    VI taken = splat_i(0);
    for (int c = 0; c < i; ++c) taken = taken | (cells[c] == t);
    cells[i] = taken ? splat_i(j) : t;
  }
  for (int i = 0; i < k; ++i) {
    VI c = cells[i] - (cells[i] >= lo);  // masks are -1: c + [c >= lo]
    cells[i] = c - (c >= hi);
  }
}

// GridWorld._wander_move: every obstacle in index order (each sees those before it at their new
// cells) moves with probability move_p (word i of the step key) to a uniformly chosen free
// neighbour (word K + i): on the grid, not the robot's cell, the goal or another obstacle; it
// stays where none is free. The neighbours: minigrid's 3x3 box (row-major) or von Neumann's 4.
// rows, cols: the obstacles' coordinates, kept beside their cells.
static JQ_INLINE void wander_move(const Config& cfg, VU k0, VU k1, VI* cells, VI* rows, VI* cols, VI robot, VI goal,
                                  VF move_p) {
  static const int box[8][2] = {{-1, -1}, {-1, 0}, {-1, 1}, {0, -1}, {0, 1}, {1, -1}, {1, 0}, {1, 1}};
  static const int cross[4][2] = {{-1, 0}, {1, 0}, {0, -1}, {0, 1}};
  const int k = cfg.n_obstacles, h = cfg.height, w = cfg.width;
  const int (*nb)[2] = cfg.minigrid ? box : cross;
  const int n_nb = cfg.minigrid ? 8 : 4;
  const VI zero = splat_i(0);
  for (int i = 0; i < k; ++i) {
    const VI cell = cells[i], row = rows[i], col = cols[i];
    VI cand[8], cand_r[8], cand_c[8], ok[8];
    VI n_free = zero;
    for (int d = 0; d < n_nb; ++d) {
      VI r = row + nb[d][0], c = col + nb[d][1];
      VI target = vmax_i(vmin_i(r, splat_i(h - 1)), zero) * w + vmax_i(vmin_i(c, splat_i(w - 1)), zero);
      VI free = (r >= zero) & (r < splat_i(h)) & (c >= zero) & (c < splat_i(w)) & (target != robot) & (target != goal);
      for (int o = 0; o < k; ++o) free = free & (cells[o] != target);
      cand[d] = target;
      cand_r[d] = r;  // read only where free (then on the grid)
      cand_c[d] = c;
      ok[d] = free;
      n_free = n_free - free;
    }
    VI pick = uniform_index(stream_word(k0, k1, k + i), (VU)vmax_i(n_free, splat_i(1)));
    VI moved = zero, moved_r = zero, moved_c = zero, rank = splat_i(-1);
    for (int d = 0; d < n_nb; ++d) {
      rank = rank - ok[d];  // cumsum(ok) - 1
      VI chosen = ok[d] & (rank == pick);
      moved = chosen ? cand[d] : moved;
      moved_r = chosen ? cand_r[d] : moved_r;
      moved_c = chosen ? cand_c[d] : moved_c;
    }
    VI moves = (n_free > zero) & (uniform_unit(stream_word(k0, k1, i)) < move_p);
    cells[i] = moves ? moved : cell;
    rows[i] = moves ? moved_r : row;
    cols[i] = moves ? moved_c : col;
  }
}

// GridWorld._blocked_moves' low four bits (up, down, left, right) for the robot at (row, col):
// bit a is set when action a's target is off the grid or holds an obstacle now (the layout lk,
// anchor; for marginal sampling only the walls, the step's word decides the rest). The
// observation "cell+neighbours" is cell * 16 + these bits.
static JQ_INLINE VI blocked4(const Config& cfg, const Scratch& scratch, VI lane_map, VI row, VI col, VU lk0, VU lk1,
                             VI anchor, VI goal) {
  const VI zero = splat_i(0), h1 = splat_i(cfg.height - 1), w1 = splat_i(cfg.width - 1);
  const VI off[4] = {row == zero, row == h1, col == zero, col == w1};
  const VI cells[4] = {vmax_i(row - 1, zero) * cfg.width + col, vmin_i(row + 1, h1) * cfg.width + col,
                       row * cfg.width + vmax_i(col - 1, zero), row * cfg.width + vmin_i(col + 1, w1)};
  VI occ[4];
  occupied<4>(cfg, scratch, lane_map, cells, lk0, lk1, anchor, goal, occ);
  VI mask = zero;
  for (int a = 0; a < 4; ++a) mask = mask | ((off[a] | occ[a]) & (1 << a));
  return mask;
}

// ------------------------------------------------- training.py, every world's
// init_agent's table for each lane: every entry q_init_low, or (Variant.random_q_init) words
// 0..T-1 of the key fold_in(agent key, 0xFFFFFFFF), entry i = low + (high - low) *
// uniform_unit(word i); there JQ_W entries of one lane at a time. The lag stays 0 (zeroed by
// the caller).
static JQ_INLINE void init_tables(const Config& cfg, const LaneInputs& in, float* q, int T, VU ak0, VU ak1) {
  if (!cfg.random_init) {
    for (int l = 0; l < JQ_W; ++l) {
      const float q0 = in.q_init[l];
      for (int i = 0; i < T; ++i) q[(size_t)l * T + i] = q0;
    }
    return;
  }
  VU ik0, ik1;
  fold_words(ak0, ak1, splat_u(0xFFFFFFFFu), &ik0, &ik1);
  VU iota;
  for (int l = 0; l < JQ_W; ++l) iota[l] = l;
  for (int l = 0; l < JQ_W; ++l) {
    const VU k0 = splat_u(ik0[l]), k1 = splat_u(ik1[l]);
    const VF low = splat_f(in.q_init[l]), span = splat_f(in.q_init_high[l] - in.q_init[l]);
    float* ql = q + (size_t)l * T;
    for (int i0 = 0; i0 < T; i0 += JQ_W) {
      VF u = uniform_unit(keyed_mix32(k0 + (iota + (uint32_t)i0) * kWeyl, k1));
      VF v = (cfg.fma & kFmaInit) ? fmadd(span, u, low) : low + span * u;
      const int m = std::min(JQ_W, T - i0);
      std::memcpy(ql + i0, &v, sizeof(float) * m);
    }
  }
}

// _decide with epsilon_greedy_action: the policy's two words of step `time` (fold_in(episode
// key, 2 time + 1)); word 0 against epsilon says explore, word 1 picks uniformly among all NA
// actions (exploring) or among the greedy ones (jaxqnav's random tie-breaking).
template <int NA>
static JQ_INLINE VI epsilon_greedy(const VF (&qrow)[NA], VU ek0, VU ek1, VI time, VF epsilon) {
  const VI zero = splat_i(0);
  VU pk0, pk1;
  fold_words(ek0, ek1, (VU)(time + time) + 1u, &pk0, &pk1);
  VU w0 = keyed_mix32(pk0, pk1);
  VU w1 = keyed_mix32(pk0 + kWeyl, pk1);
  VI explore = uniform_unit(w0) < epsilon;
  VF best = row_max<NA>(qrow);
  VI tie[NA];
  VI n_ties = zero;
  for (int a = 0; a < NA; ++a) {
    tie[a] = qrow[a] == best;
    n_ties = n_ties - tie[a];
  }
  VI n = explore ? splat_i(NA) : n_ties;
  VI pick = uniform_index(w1, (VU)n);
  VI action = zero, rank = zero;
  for (int a = 0; a < NA; ++a) {
    VI cand = explore | tie[a];
    action = (cand & (rank == pick)) ? splat_i(a) : action;
    rank = rank - cand;
  }
  return action;
}

// The Q-learning update of each active lane's entry (obs, action) and the averaged table's
// correction (rules.py q_learning, _record_change): target = r + gamma (1 - terminated) max
// Q(s', .), Q += alpha (target - Q), lag -= change * episode; `next` is Q(s', .) as read
// before the update. Returns the entry's new value (the old one on an inactive lane).
template <int NA>
static JQ_INLINE VF q_learning_update(const Config& cfg, float* q, float* lag, const VF (&qrow)[NA],
                                      const VF (&next)[NA], VI action, VI index, VF reward, VI terminated,
                                      VI active, VF alpha, VF gamma, VI episode) {
  VF best_next = row_max<NA>(next);
  VF discount = gamma * (1.0f - (terminated ? splat_f(1.0f) : splat_f(0.0f)));
  VF q_sa = qrow[0];
  for (int a = 1; a < NA; ++a) q_sa = action == a ? qrow[a] : q_sa;
  VF target = (cfg.fma & kFmaTd) ? fmadd(discount, best_next, reward) : reward + discount * best_next;
  VF td = target - q_sa;
  VF updated = (cfg.fma & kFmaQ) ? fmadd(alpha, td, q_sa) : q_sa + alpha * td;
  VF new_q = active ? updated : q_sa;
  if (cfg.track_mean) {
    VF lag_sa = gather_f(lag, index);
    VF change = new_q - q_sa;
    VF ep_f = __builtin_convertvector(episode, VF);
    VF lagged = (cfg.fma & kFmaLag) ? fmadd(-change, ep_f, lag_sa) : lag_sa - change * ep_f;
    VF new_lag = active ? lagged : lag_sa;
    scatter_f(lag, index, new_lag, active);
  }
  scatter_f(q, index, new_q, active);
  return new_q;
}

// The packed metrics of each lane whose episode ends now (`record`): return (float bits),
// length, success, collisions.
static JQ_INLINE void record_episodes(int32_t* metrics, int E, VI record, VI episode, VF ep_return, VI length,
                                      VI success, VI collisions) {
  if (!any(record)) return;
  for (int l = 0; l < JQ_W; ++l) {
    if (!record[l]) continue;
    int32_t* m = metrics + ((size_t)l * E + episode[l]) * 4;
    float r = ep_return[l];
    std::memcpy(&m[0], &r, 4);
    m[1] = length[l];
    m[2] = success[l] ? 1 : 0;
    m[3] = collisions[l];
  }
}

// Variant.snapshots: a lane that has just run `budget` episodes (`episode` already counts the
// one that ended) copies its tables there.
static JQ_INLINE void take_snapshots(const Scratch& scratch, const float* q, const float* lag, int T, VI ended,
                                     VI episode) {
  for (int i = 0; i < scratch.n_snap; ++i) {
    VI reached = ended & (episode == scratch.snap_budget[i]);
    if (!any(reached)) continue;
    for (int l = 0; l < JQ_W; ++l) {
      if (!reached[l] || !scratch.snap_q[l]) continue;
      std::memcpy(scratch.snap_q[l] + (size_t)i * T, q + (size_t)l * T, sizeof(float) * T);
      std::memcpy(scratch.snap_lag[l] + (size_t)i * T, lag + (size_t)l * T, sizeof(float) * T);
    }
  }
}

// ------------------------------------------------------------------ the group
// Runs JQ_W agents (lanes) to the end of their episode limits. `in` holds each lane's inputs
// (lanes past the batch have limit 0); q and lag are the lanes' [S, A] tables back to back
// (lag nullptr when cfg.track_mean is 0), metrics their [E, 4] rows, all already zeroed
// except for what is written here.
// NA: the number of actions (4, or 8 with the diagonals: GridWorld.action_deltas' order);
// NB: the observation is "cell+neighbours" (cfg.neighbours; a template parameter so that the
// plain-cell loop carries none of it).
template <int NA, bool NB>
static void run_group(const Config& cfg, const LaneInputs& in, float* q, float* lag, int32_t* metrics,
                      Scratch& scratch) {
  const int S = cfg.height * cfg.width, A = NA, E = cfg.num_episodes, K = cfg.n_obstacles;
  const int T = cfg.num_states * A;  // one table's entries
  VU ak0, ak1;
  VI limit, max_steps, start, goal, start_row, start_col;
  VF alpha, gamma, epsilon, r_goal, r_coll, r_step, r_diag, move_p;
  VI lane_q, lane_map;
  for (int l = 0; l < JQ_W; ++l) {
    ak0[l] = in.key0[l];
    ak1[l] = in.key1[l];
    limit[l] = in.limit[l];
    max_steps[l] = in.max_steps[l];
    start[l] = in.start[l];
    goal[l] = in.goal[l];
    start_row[l] = in.start[l] / cfg.width;
    start_col[l] = in.start[l] % cfg.width;
    alpha[l] = in.alpha[l];
    gamma[l] = in.gamma[l];
    epsilon[l] = in.epsilon[l];
    r_goal[l] = in.reward_goal[l];
    r_coll[l] = in.reward_collision[l];
    r_step[l] = in.reward_step[l];
    r_diag[l] = in.reward_diagonal[l];
    move_p[l] = in.move_probability[l];
    lane_q[l] = l * T;
    lane_map[l] = l * S;
  }
  init_tables(cfg, in, q, T, ak0, ak1);

  // init_agent
  VU ek0, ek1;
  fold_words(ak0, ak1, splat_u(0), &ek0, &ek1);
  VI cell = start, row = start_row, col = start_col;
  VU lk0 = ek0, lk1 = ek1;
  VI anchor = start;
  if (cfg.motion == kStatic) {
    lk0 = splat_u(0);
    lk1 = splat_u(0);
    anchor = splat_i(0);
  }
  VI episode = splat_i(0), time = splat_i(0), collisions = splat_i(0);
  VF ep_return = splat_f(0.0f);
  VI lane_eps;  // each lane's row of the epsilon table (cfg.eps_table)
  for (int l = 0; l < JQ_W; ++l) lane_eps[l] = l * E;
  if (cfg.eps_table) epsilon = gather_f(scratch.epsilon, lane_eps);
  // wandering obstacles: each lane's K cells (and their coordinates), Floyd's draw at a reset
  VI wcells[kMaxWander], wrows[kMaxWander], wcols[kMaxWander];
  if (cfg.motion == kWander) {
    floyd_cells(cfg, ek0, ek1, start, goal, wcells);
    for (int i = 0; i < K; ++i) row_col(wcells[i], cfg.width, &wrows[i], &wcols[i]);
    scratch.wander = wcells;
  }
  // the state the table is indexed by: the cell, or cell * 16 + its blocked bits
  VI mask = NB ? blocked4(cfg, scratch, lane_map, row, col, lk0, lk1, anchor, goal) : splat_i(0);
  VI obs = NB ? cell * 16 + mask : cell;
  VF qrow[NA];
  load_rows<NA>(q, lane_q + obs * A, qrow);

  const VI zero = splat_i(0);
  for (;;) {
    VI active = episode < limit;
    if (!any(active)) break;

    // _decide: the policy's two words, epsilon_greedy_action
    VI action = epsilon_greedy<NA>(qrow, ek0, ek1, time, epsilon);
    VU ev0, ev1;
    fold_words(ek0, ek1, (VU)(time + time), &ev0, &ev1);

    // _agent_step / GridWorld._move_robot
    VI time1 = time + 1;
    VI truncated = time1 >= max_steps;
    // masks are -1: up -1, down +1, left -1, right +1 (ACTIONS_4, then ACTIONS_8's up_left,
    // up_right, down_left, down_right)
    VI dr, dc, diagonal = zero;
    if (NA == 4) {
      dr = (action == 0) - (action == 1);
      dc = (action == 2) - (action == 3);
    } else {
      dr = ((action == 0) | (action == 4) | (action == 5)) - ((action == 1) | (action == 6) | (action == 7));
      dc = ((action == 2) | (action == 4) | (action == 6)) - ((action == 3) | (action == 5) | (action == 7));
      diagonal = action >= 4;
    }
    VI trow = row + dr, tcol = col + dc;
    VI off = (trow < zero) | (trow >= splat_i(cfg.height)) | (tcol < zero) | (tcol >= splat_i(cfg.width));
    trow = vmax_i(vmin_i(trow, splat_i(cfg.height - 1)), zero);
    tcol = vmax_i(vmin_i(tcol, splat_i(cfg.width - 1)), zero);
    VI tc = trow * cfg.width + tcol;
    VI collision;
    if (NA == 4 && NB) {
      // the state's blocked bits hold this very test (the same layout, the same target)
      collision = ((mask >> action) & 1) != 0;
    } else if (NA == 8 && cfg.no_corner_cutting) {
      // _no_corner_cutting: a diagonal also needs the two orthogonal cells it passes free
      // (on the grid whenever its target is; clipped, and then unread, when it is not)
      const VI cells[3] = {tc, vmax_i(vmin_i(row + dr, splat_i(cfg.height - 1)), zero) * cfg.width + col,
                           row * cfg.width + vmax_i(vmin_i(col + dc, splat_i(cfg.width - 1)), zero)};
      VI occ[3];
      occupied<3>(cfg, scratch, lane_map, cells, lk0, lk1, anchor, goal, occ);
      collision = off | occ[0] | (diagonal & (occ[1] | occ[2]));
    } else {
      const VI cells[1] = {tc};
      VI occ[1];
      occupied<1>(cfg, scratch, lane_map, cells, lk0, lk1, anchor, goal, occ);
      collision = off | occ[0];
    }
    if (cfg.sampling == kMarginal) {
      // marginal sampling: no layout; the target (clipped onto the grid) is blocked when word 0
      // of the step key is below round(blocked_probability * 2**32), the goal never
      VU word = stream_word(ev0, ev1, 0);
      collision = collision | ((VI)(word < splat_u(cfg.blocked_threshold)) & (tc != goal));
    }
    VI moves_into = ~collision;  // whether the robot enters its target
    if (cfg.motion == kWander && cfg.minigrid) {
      // MiniGrid: the collision was judged on the obstacles before they move; they move now
      // (avoiding the robot's current cell), and the robot then enters its target if the
      // target is free after that
      wander_move(cfg, ev0, ev1, wcells, wrows, wcols, cell, goal, move_p);
      VI taken = splat_i(0);
      for (int i = 0; i < K; ++i) taken = taken | (wcells[i] == tc);
      moves_into = ~off & ~taken;
    }
    VI nrow = moves_into ? trow : row;
    VI ncol = moves_into ? tcol : col;
    VI ncell = nrow * cfg.width + ncol;
    if (cfg.motion == kWander && !cfg.minigrid)  // von Neumann: the obstacles move after the robot
      wander_move(cfg, ev0, ev1, wcells, wrows, wcols, ncell, goal, move_p);
    VI success = ncell == goal;
    // a wandering obstacle ends the episode when hit
    VI terminated = cfg.motion == kWander ? success | collision : success;
    VF move_reward = NA == 8 ? (diagonal ? r_diag : r_step) : r_step;  // diagonal_step_reward
    VF reward = collision ? r_coll : move_reward + (success ? r_goal : splat_f(0.0f));
    if (cfg.motion == kTeleport && cfg.sampling == kFull) {
      VU coin = stream_word(ev0, ev1, K);
      VI redraw = uniform_unit(coin) < move_p;
      lk0 = redraw ? ev0 : lk0;
      lk1 = redraw ? ev1 : lk1;
      anchor = redraw ? ncell : anchor;
    }

    // the observation after the step (the moved state's, for learning)
    VI nmask = NB ? blocked4(cfg, scratch, lane_map, nrow, ncol, lk0, lk1, anchor, goal) : zero;
    VI nobs = NB ? ncell * 16 + nmask : ncell;

    // Q-learning and the average table's correction
    VF next[NA];
    load_rows<NA>(q, lane_q + nobs * A, next);
    VF new_q = q_learning_update<NA>(cfg, q, lag, qrow, next, action, lane_q + obs * A + action, reward,
                                     terminated, active, alpha, gamma, episode);

    // the episode's metrics
    ep_return = ep_return + reward;
    collisions = collisions + (collision & 1);
    VI done = terminated | truncated;
    VI record = active & done;
    record_episodes(metrics, E, record, episode, ep_return, time1, success, collisions);
    // the row to act from next: Q(s', .) as gathered, with this update where s' == s
    VI same = nobs == obs;
    for (int a = 0; a < NA; ++a) qrow[a] = (same & (action == a)) ? new_q : next[a];
    if (any(done)) {
      VU nk0, nk1;
      fold_words(ak0, ak1, (VU)(episode + 1), &nk0, &nk1);
      time = done ? zero : time1;
      ep_return = done ? splat_f(0.0f) : ep_return;
      collisions = done ? zero : collisions;
      ek0 = done ? nk0 : ek0;
      ek1 = done ? nk1 : ek1;
      episode = episode - done;
      take_snapshots(scratch, q, lag, T, done & active, episode);  // Variant.snapshots
      if (cfg.eps_table)  // the next episode's epsilon (a finished lane keeps its last)
        epsilon = done ? gather_f(scratch.epsilon, lane_eps + vmin_i(episode, splat_i(E - 1))) : epsilon;
      // the automatic reset (GridWorld.step_autoreset: the fresh layout of the next episode)
      cell = done ? start : ncell;
      row = done ? start_row : nrow;
      col = done ? start_col : ncol;
      if (cfg.motion != kStatic) {
        lk0 = done ? nk0 : lk0;
        lk1 = done ? nk1 : lk1;
        anchor = done ? start : anchor;
      }
      if (cfg.motion == kWander) {  // the next episode's obstacles
        VI fresh_cells[kMaxWander];
        floyd_cells(cfg, nk0, nk1, start, goal, fresh_cells);
        for (int i = 0; i < K; ++i) {
          wcells[i] = done ? fresh_cells[i] : wcells[i];
          row_col(wcells[i], cfg.width, &wrows[i], &wcols[i]);
        }
      }
      if (NB) {  // the fresh state's blocked bits (the next episode's layout)
        VI fmask = blocked4(cfg, scratch, lane_map, start_row, start_col, lk0, lk1, anchor, goal);
        mask = done ? fmask : nmask;
        obs = done ? start * 16 + fmask : nobs;
      } else {
        obs = cell;
      }
      VF fresh[NA];
      load_rows<NA>(q, lane_q + obs * A, fresh);
      for (int a = 0; a < NA; ++a) qrow[a] = done ? fresh[a] : qrow[a];
    } else {
      time = time1;
      cell = ncell;
      row = nrow;
      col = ncol;
      mask = nmask;
      obs = nobs;
    }
  }
}

// ------------------------------------------------------------- the word limit
// The kernel's own rate of producing hash32 words (the benchmark's "kernel word limit"):
// `steps` agent-steps for each of the JQ_W lanes starting at agent `first`, each drawing
// `n_words` words stream_word(k0 + step, k1, i) as the trainer's step does (k0 = agent *
// 2654435761, k1 = 12345, as benchmark_throughput.word_limit's JAX loop) and XOR-folding them
// into a carried word, returned folded over the lanes so that nothing is dead code.
static uint32_t word_probe(int64_t first, int64_t steps, int n_words) {
  VU k0, k1 = splat_u(12345u), acc = splat_u(0u);
  for (int l = 0; l < JQ_W; ++l) k0[l] = (uint32_t)(first + l) * 2654435761u;
  for (int64_t t = 0; t < steps; ++t) {
    VU kt = k0 + (uint32_t)t;
#pragma GCC unroll 4
    for (int i = 0; i < n_words; ++i) acc = acc ^ stream_word(kt, k1, (uint32_t)i);
  }
  uint32_t out = 0;
  for (int l = 0; l < JQ_W; ++l) out ^= acc[l];
  return out;
}
