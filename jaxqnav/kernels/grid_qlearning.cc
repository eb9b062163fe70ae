// jaxqnav's tabular Q-learning loop on the grid worlds as a native CPU kernel, called from
// JAX through XLA's FFI (jax.ffi.ffi_call; see jaxqnav/kernels/__init__.py).
//
// It runs what jaxqnav.training.run_agents runs for the configuration it supports (static
// maps, teleporting and wandering obstacles, 4- or 8-connectivity with either diagonal rule,
// full or marginal sampling, distinct or independent obstacles, a text map's walls beside
// teleporting obstacles, the observations "cell" and "cell+neighbours"; Q-learning with
// epsilon-greedy, a constant or scheduled epsilon (the schedule's per-episode values computed
// by the JAX path's schedule_value), a constant or random Q init; the averaged table's
// correction, auto-reset, truncation and the packed [E, 4] metrics), and on tabular MDPs
// (tabular_qlearning_lanes.inc, the handler JaxqnavTabularQLearning), reading the same hash32
// words and doing the same float32 operations in the same order, so its results are
// bit-identical (tests/test_kernels.py). Lanes are agents: a group of 16 (AVX-512), 8 (AVX2)
// or 4 (portable GCC vectors) agents is stepped together, each lane its own agent, until the
// group's last agent has finished; finished lanes are masked. (Refilling a finished lane with
// the next agent was tried and measured no faster.) The instruction set is chosen at run time
// with __builtin_cpu_supports (or forced with the `isa` attribute), and the groups are shared
// among `threads` threads.
//
// Build: g++ -O3 -std=c++17 -fPIC -shared -ffp-contract=off -pthread -I<jax.ffi.include_dir()>
// (-ffp-contract=off: every fused multiply-add is explicit, where XLA:CPU fuses one; see kFma*).

#include <immintrin.h>

#include <algorithm>
#include <atomic>
#include <cmath>
#include <cstdint>
#include <cstring>
#include <string>
#include <thread>
#include <vector>

#include "xla/ffi/api/ffi.h"

namespace ffi = xla::ffi;

#define JQ_INLINE inline __attribute__((always_inline))

namespace jq {

constexpr uint32_t kWeyl = 0x9E3779B9u;
constexpr uint32_t kFoldMul = 0x85EBCA77u;
constexpr uint32_t kFoldSalt = 0x27D4EB2Fu;
constexpr uint32_t kChildSalt = 0x165667B1u;

constexpr int kStatic = 0;
constexpr int kTeleport = 1;
constexpr int kWander = 2;
constexpr int kTabular = 3;  // not a grid: a tabular MDP (TabularTables)
constexpr int kMaxTabularActions = 8;
constexpr int kMaxWander = 64;  // wandering obstacles: at most this many
constexpr int kMaxDistinct = 256;  // distinct teleport layouts: at most this many obstacles

// GridSpec.obstacle_sampling (teleport): every obstacle drawn, or only "is the target blocked"
constexpr int kFull = 0;
constexpr int kMarginal = 1;

// Which multiply-adds are fused (one rounding), as XLA:CPU compiles the JAX step:
// the TD target r + discount * max Q(s'), the update q + alpha * td, the correction
// lag - change * episode.
constexpr int kFmaTd = 1;
constexpr int kFmaQ = 2;
constexpr int kFmaLag = 4;
constexpr int kFmaInit = 8;  // the random Q init low + (high - low) * u

enum Isa { kAuto = 0, kPortable = 1, kAvx2 = 2, kAvx512 = 3 };

struct Config {
  int height, width, n_obstacles, motion, overlap, num_episodes, fma;
  int sampling;                // kFull or kMarginal (teleport only)
  uint32_t blocked_threshold;  // marginal: a target is blocked when the step's word 0 is below this
  int track_mean;              // the averaged table's correction is kept (q_mean returned)
  int keep_q;                  // the tables are returned (else each thread learns in its scratch)
  int eps_table;               // epsilon per episode from a [N, E] table (a schedule), else constant
  int random_init;             // Q init uniform in [q_init_low, q_init_high) (training.init_agent)
  int n_actions;               // 4, or 8 (connectivity 8: the diagonals)
  int no_corner_cutting;       // diagonal_rule "no_corner_cutting" (8 actions)
  int walls;                   // GridSpec.walls: the map's fixed walls beside teleporting obstacles
  int neighbours;              // observation "cell+neighbours": state = cell * 16 + the 4 blocked bits
  int num_states;              // the table's rows: H * W, or H * W * 16 with neighbours
  int minigrid;                // wander_rule "minigrid" (the 8 box neighbours; obstacles move first)
};

// Number of float32 / int32 per-agent parameters (packed by the Python side).
// alpha, gamma, epsilon, q_init (low), reward_goal, reward_collision, reward_step, move_p,
// q_init_high, the diagonal move's reward (grid.diagonal_step_reward)
constexpr int kFloatParams = 10;
constexpr int kIntParams = 4;    // max_steps, limit, start cell, goal cell
constexpr int kMaxLanes = 16;

struct LaneInputs {
  uint32_t key0[kMaxLanes], key1[kMaxLanes];
  int32_t limit[kMaxLanes], max_steps[kMaxLanes], start[kMaxLanes], goal[kMaxLanes];
  float alpha[kMaxLanes], gamma[kMaxLanes], epsilon[kMaxLanes], q_init[kMaxLanes];
  float reward_goal[kMaxLanes], reward_collision[kMaxLanes], reward_step[kMaxLanes], move_probability[kMaxLanes];
  float q_init_high[kMaxLanes], reward_diagonal[kMaxLanes];
};

// A tabular MDP (envs/tabular.py), shared by every agent of the batch; see sample_state.
struct TabularTables {
  const float* cdf;      // [S * A + 1, S + 1]: rows (s, a), then the start distribution: the
                         // running maxima of the JAX path's cumsum, then its last entry
  const float* rewards;  // [S, A, S] rewards[s, a, s']
  const int32_t* flags;  // [S] bit 0: terminal, bit 1: goal
};

struct Scratch {
  int32_t* map = nullptr;               // [lanes, S] static map of each lane (int32 for gathers)
  float* epsilon = nullptr;             // [lanes, E] each lane's epsilon per episode (cfg.eps_table)
  const uint32_t* thresholds = nullptr;  // [S + 2] rng.index_thresholds(j, H*W - 2)
  const void* wander = nullptr;          // the lanes' wandering obstacle cells (VI [K], run_group's)
  // Variant.snapshots: the episode counts after which (q, lag) are also kept, and where each
  // lane's copies go ([n_snap] tables of its agent in q_snapshots and q_mean_snapshots)
  int n_snap = 0;
  const int32_t* snap_budget = nullptr;
  float* snap_q[kMaxLanes] = {};    // nullptr: a padding lane
  float* snap_lag[kMaxLanes] = {};
  const TabularTables* tab = nullptr;  // motion kTabular: the MDP
};

}  // namespace jq

// ----------------------------------------------------------- one copy per ISA
#pragma GCC push_options
#pragma GCC target("avx512f,avx512bw,avx512dq,avx512vl,fma")
namespace jq::avx512 {
using namespace jq;
#define JQ_W 16
#define JQ_ISA_AVX512 1
#include "grid_qlearning_lanes.inc"
#include "tabular_qlearning_lanes.inc"
#undef JQ_ISA_AVX512
#undef JQ_W
}  // namespace jq::avx512
#pragma GCC pop_options

#pragma GCC push_options
#pragma GCC target("avx2,fma")
namespace jq::avx2 {
using namespace jq;
#define JQ_W 8
#define JQ_ISA_AVX2 1
#include "grid_qlearning_lanes.inc"
#include "tabular_qlearning_lanes.inc"
#undef JQ_ISA_AVX2
#undef JQ_W
}  // namespace jq::avx2
#pragma GCC pop_options

namespace jq::portable {
using namespace jq;
#define JQ_W 4
#include "grid_qlearning_lanes.inc"
#include "tabular_qlearning_lanes.inc"
#undef JQ_W
}  // namespace jq::portable

namespace jq {

static int choose_isa(int requested) {
  if (requested != kAuto) return requested;
  __builtin_cpu_init();
  if (__builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512dq") &&
      __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512vl"))
    return kAvx512;
  if (__builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma")) return kAvx2;
  return kPortable;
}

static int lanes_of(int isa) { return isa == kAvx512 ? 16 : isa == kAvx2 ? 8 : 4; }

struct Problem {
  Config cfg;
  int64_t n_agents;
  const uint32_t* keys;     // [N, 2]
  const float* fparams;     // [N, kFloatParams]
  const int32_t* iparams;   // [N, kIntParams]
  const uint8_t* map;       // [N, S] (static, or the walls) or unused
  const float* eps;         // [N, E] epsilon per episode (cfg.eps_table) or unused
  float* q;                 // [N, S, A] (nullptr: not returned)
  float* lag;               // [N, S, A]: the correction, then q_mean (nullptr: not tracked)
  int32_t* metrics;         // [N, E, 4]
  int n_snap;               // Variant.snapshots' length (0: none)
  const int32_t* snap_budget;  // [n_snap] increasing episode counts
  float* q_snap;            // [N, n_snap, S, A]
  float* q_mean_snap;       // [N, n_snap, S, A]: the correction's copies, then the snapshots' q_mean
  std::vector<uint32_t> thresholds;
  TabularTables tab;        // motion kTabular
};

// training.average_table: q + lag * (1 / count), the product rounded on its own (no FMA; the
// build's -ffp-contract=off keeps it so), q itself where lag is 0
static inline float average(float q, float lag, float recip) { return q + (lag == 0.0f ? 0.0f : lag * recip); }

static void run_one_group(const Problem& p, int isa, int64_t group, std::vector<float>& tq,
                          std::vector<float>& tlag, std::vector<int32_t>& tmet, std::vector<int32_t>& map,
                          std::vector<float>& eps) {
  const int lanes = lanes_of(isa);
  const int S = p.cfg.height * p.cfg.width, A = p.cfg.n_actions, E = p.cfg.num_episodes;
  const int T = p.cfg.num_states * A;  // one table's entries
  const int64_t first = group * lanes;
  const int n = (int)std::min<int64_t>(lanes, p.n_agents - first);
  LaneInputs in;
  for (int l = 0; l < lanes; ++l) {
    // lanes past the batch repeat its last agent with limit 0 (never written back)
    int64_t a = first + std::min(l, n - 1);
    const float* f = p.fparams + a * kFloatParams;
    const int32_t* i = p.iparams + a * kIntParams;
    in.key0[l] = p.keys[2 * a];
    in.key1[l] = p.keys[2 * a + 1];
    in.alpha[l] = f[0];
    in.gamma[l] = f[1];
    in.epsilon[l] = f[2];
    in.q_init[l] = f[3];
    in.reward_goal[l] = f[4];
    in.reward_collision[l] = f[5];
    in.reward_step[l] = f[6];
    in.move_probability[l] = f[7];
    in.q_init_high[l] = f[8];
    in.reward_diagonal[l] = f[9];
    in.max_steps[l] = i[0];
    in.limit[l] = l < n ? i[1] : 0;
    in.start[l] = i[2];
    in.goal[l] = i[3];
    if (p.cfg.motion == kStatic || p.cfg.walls)
      for (int c = 0; c < S; ++c) map[(size_t)l * S + c] = p.map[a * S + c];
    if (p.cfg.eps_table) std::memcpy(eps.data() + (size_t)l * E, p.eps + a * E, sizeof(float) * E);
  }
  Scratch scratch;
  scratch.map = map.data();
  scratch.epsilon = eps.data();
  scratch.thresholds = p.thresholds.data();
  scratch.n_snap = p.n_snap;
  scratch.snap_budget = p.snap_budget;
  scratch.tab = &p.tab;
  for (int l = 0; l < n && p.n_snap; ++l) {
    scratch.snap_q[l] = p.q_snap + (first + l) * p.n_snap * T;
    scratch.snap_lag[l] = p.q_mean_snap + (first + l) * p.n_snap * T;
  }
  const bool full = n == lanes && p.cfg.keep_q;  // the lanes' tables are the outputs' rows
  float* q = full ? p.q + first * T : tq.data();
  const bool mean = p.cfg.track_mean;
  float* lag = !mean ? nullptr : full ? p.lag + first * T : tlag.data();
  int32_t* met = n == lanes ? p.metrics + first * E * 4 : tmet.data();
  if (mean) std::memset(lag, 0, sizeof(float) * (size_t)lanes * T);
  std::memset(met, 0, sizeof(int32_t) * (size_t)lanes * E * 4);
  // one instantiation per (instruction set, number of actions, observation); a tabular MDP's
  // per (instruction set, number of actions)
#define JQ_TAB(ns, na) \
  case na: ns::run_tabular_group<na>(p.cfg, in, q, lag, met, scratch); break
#define JQ_RUN(ns)                                                                  \
  do {                                                                              \
    if (p.cfg.motion == kTabular) {                                                 \
      switch (A) {                                                                  \
        JQ_TAB(ns, 1); JQ_TAB(ns, 2); JQ_TAB(ns, 3); JQ_TAB(ns, 4);                 \
        JQ_TAB(ns, 5); JQ_TAB(ns, 6); JQ_TAB(ns, 7); default: JQ_TAB(ns, 8);        \
      }                                                                             \
    } else if (A == 8) {                                                            \
      p.cfg.neighbours ? ns::run_group<8, true>(p.cfg, in, q, lag, met, scratch)    \
                       : ns::run_group<8, false>(p.cfg, in, q, lag, met, scratch);  \
    } else {                                                                        \
      p.cfg.neighbours ? ns::run_group<4, true>(p.cfg, in, q, lag, met, scratch)    \
                       : ns::run_group<4, false>(p.cfg, in, q, lag, met, scratch);  \
    }                                                                               \
  } while (0)
  switch (isa) {
    case kAvx512: JQ_RUN(avx512); break;
    case kAvx2: JQ_RUN(avx2); break;
    default: JQ_RUN(portable); break;
  }
#undef JQ_TAB
#undef JQ_RUN
  // the snapshots of an agent stopped before their budget hold its final tables; then
  // training.finish: q_mean_snapshot = average(q_snap, lag_snap, min(budget, max(limit, 1))),
  // rounded as q_mean below
  for (int l = 0; l < n && p.n_snap; ++l) {
    for (int i = 0; i < p.n_snap; ++i) {
      float* sq = scratch.snap_q[l] + (size_t)i * T;
      float* sm = scratch.snap_lag[l] + (size_t)i * T;
      if (p.snap_budget[i] > in.limit[l]) {
        std::memcpy(sq, q + (size_t)l * T, sizeof(float) * T);
        std::memcpy(sm, lag + (size_t)l * T, sizeof(float) * T);
      }
      const float recip = 1.0f / std::min((float)p.snap_budget[i], (float)std::max(in.limit[l], 1));
      for (int e = 0; e < T; ++e) sm[e] = average(sq[e], sm[e], recip);
    }
  }
  // training.finish: q_mean = average_table(q, lag, max(limit, 1))
  for (int l = 0; mean && l < n; ++l) {
    const float recip = 1.0f / (float)std::max(in.limit[l], 1);
    float* ql = q + (size_t)l * T;
    float* ml = lag + (size_t)l * T;
    for (int i = 0; i < T; ++i) ml[i] = average(ql[i], ml[i], recip);
  }
  if (!full && p.cfg.keep_q) {
    std::memcpy(p.q + first * T, q, sizeof(float) * (size_t)n * T);
    if (mean) std::memcpy(p.lag + first * T, lag, sizeof(float) * (size_t)n * T);
  }
  if (n != lanes) std::memcpy(p.metrics + first * E * 4, met, sizeof(int32_t) * (size_t)n * E * 4);
}

static void run_all(const Problem& p, int isa, int threads) {
  const int lanes = lanes_of(isa);
  const int S = p.cfg.height * p.cfg.width, A = p.cfg.n_actions, E = p.cfg.num_episodes;
  const int T = p.cfg.num_states * A;  // one table's entries
  const int64_t groups = (p.n_agents + lanes - 1) / lanes;
  if (threads <= 0) threads = (int)std::max(1u, std::thread::hardware_concurrency());
  threads = (int)std::max<int64_t>(1, std::min<int64_t>(threads, groups));
  std::atomic<int64_t> next{0};
  auto worker = [&]() {
    std::vector<float> tq((size_t)lanes * T), tlag(p.cfg.track_mean ? (size_t)lanes * T : 0);
    std::vector<int32_t> tmet((size_t)lanes * E * 4);
    std::vector<int32_t> map(p.cfg.motion == kStatic || p.cfg.walls ? (size_t)lanes * S : 1);
    std::vector<float> eps(p.cfg.eps_table ? (size_t)lanes * E : 1);
    for (int64_t g; (g = next.fetch_add(1)) < groups;) run_one_group(p, isa, g, tq, tlag, tmet, map, eps);
  };
  if (threads == 1) {
    worker();
    return;
  }
  std::vector<std::thread> pool;
  for (int t = 0; t < threads; ++t) pool.emplace_back(worker);
  for (auto& t : pool) t.join();
}

// rng.index_thresholds(j, n) for j = 0..count-1 (uint32 arithmetic, wrapping as in JAX)
static std::vector<uint32_t> index_thresholds(uint32_t n, int count) {
  uint64_t q = (uint64_t(1) << 32) / n, r = (uint64_t(1) << 32) % n;
  std::vector<uint32_t> out(count);
  for (int j = 0; j < count; ++j)
    out[j] = uint32_t(j) * uint32_t(q) + (uint32_t(j) * uint32_t(r) + (n - 1)) / n;
  return out;
}

// The buffers and attributes every world shares, checked (a size that disagrees with keys
// [N, 2], metrics [N, E, 4] and a table of NS x A entries is refused) and bound into p.
static ffi::Error bind_common(Problem& p, ffi::Buffer<ffi::U32>& keys, ffi::Buffer<ffi::F32>& fparams,
                              ffi::Buffer<ffi::S32>& iparams, ffi::Buffer<ffi::F32>& epsilon,
                              ffi::Buffer<ffi::S32>& snapshots, ffi::ResultBuffer<ffi::F32>& q,
                              ffi::ResultBuffer<ffi::F32>& q_mean, ffi::ResultBuffer<ffi::S32>& metrics,
                              ffi::ResultBuffer<ffi::F32>& q_snap, ffi::ResultBuffer<ffi::F32>& q_mean_snap,
                              int64_t NS, int64_t A, int fma, int random_init) {
  if (keys.dimensions().size() < 1 || keys.dimensions().back() != 2)
    return ffi::Error::InvalidArgument("jaxqnav kernel: keys must be [..., 2]");
  const int64_t N = (int64_t)keys.element_count() / 2;
  auto md = metrics->dimensions();
  if (md.size() < 2 || md.back() != 4)
    return ffi::Error::InvalidArgument("jaxqnav kernel: metrics must be [..., E, 4]");
  const int64_t E = md[md.size() - 2];
  if ((int64_t)fparams.element_count() != N * kFloatParams || (int64_t)iparams.element_count() != N * kIntParams ||
      ((int64_t)q->element_count() != N * NS * A && q->element_count() != 0) ||
      ((int64_t)q_mean->element_count() != N * NS * A && q_mean->element_count() != 0) ||
      (q->element_count() == 0 && q_mean->element_count() != 0) ||
      (int64_t)metrics->element_count() != N * E * 4 ||
      ((int64_t)epsilon.element_count() != N * E && epsilon.element_count() != 0) ||
      (int64_t)q_snap->element_count() != N * (int64_t)snapshots.element_count() * NS * A ||
      (int64_t)q_mean_snap->element_count() != N * (int64_t)snapshots.element_count() * NS * A ||
      (snapshots.element_count() && q_mean->element_count() == 0))
    return ffi::Error::InvalidArgument("jaxqnav kernel: inconsistent buffer sizes");
  const int32_t* ip = iparams.typed_data();
  for (int64_t a = 0; a < N; ++a) {
    const int32_t* i = ip + a * kIntParams;
    if (i[0] < 1 || i[1] < 0 || i[1] > E)
      return ffi::Error::InvalidArgument("jaxqnav kernel: max_steps or limit out of range");
  }
  p.cfg = Config{};
  p.cfg.num_episodes = (int)E;
  p.cfg.fma = fma;
  p.cfg.track_mean = q_mean->element_count() != 0;
  p.cfg.keep_q = q->element_count() != 0;
  p.cfg.eps_table = epsilon.element_count() != 0;
  p.cfg.random_init = random_init != 0;
  p.cfg.n_actions = (int)A;
  p.cfg.num_states = (int)NS;
  p.n_agents = N;
  p.keys = keys.typed_data();
  p.fparams = fparams.typed_data();
  p.iparams = ip;
  p.map = nullptr;
  p.n_snap = (int)snapshots.element_count();
  p.snap_budget = snapshots.typed_data();
  for (int i = 0; i < p.n_snap; ++i)
    if (p.snap_budget[i] < 1 || (i && p.snap_budget[i] <= p.snap_budget[i - 1]))
      return ffi::Error::InvalidArgument("jaxqnav kernel: snapshots must be increasing episode counts >= 1");
  p.q_snap = q_snap->typed_data();
  p.q_mean_snap = q_mean_snap->typed_data();
  p.eps = epsilon.typed_data();
  p.q = p.cfg.keep_q ? q->typed_data() : nullptr;
  p.lag = p.cfg.track_mean ? q_mean->typed_data() : nullptr;  // holds the correction until finish
  p.metrics = metrics->typed_data();
  p.tab = TabularTables{nullptr, nullptr, nullptr};
  return ffi::Error::Success();
}

// The instruction set chosen (refused where the CPU lacks the one asked for), then the run.
static ffi::Error run_problem(const Problem& p, int isa, int threads) {
  if (p.n_agents == 0) return ffi::Error::Success();
  int chosen = choose_isa(isa);
  if (chosen == kAvx512 && !__builtin_cpu_supports("avx512f"))
    return ffi::Error::InvalidArgument("jaxqnav kernel: isa=avx512 requested but the CPU lacks AVX-512");
  if (chosen == kAvx2 && !__builtin_cpu_supports("avx2"))
    return ffi::Error::InvalidArgument("jaxqnav kernel: isa=avx2 requested but the CPU lacks AVX2");
  run_all(p, chosen, threads);
  return ffi::Error::Success();
}

static ffi::Error GridQLearningImpl(ffi::Buffer<ffi::U32> keys, ffi::Buffer<ffi::F32> fparams,
                                    ffi::Buffer<ffi::S32> iparams, ffi::Buffer<ffi::U8> map,
                                    ffi::Buffer<ffi::F32> epsilon, ffi::Buffer<ffi::S32> snapshots,
                                    ffi::ResultBuffer<ffi::F32> q, ffi::ResultBuffer<ffi::F32> q_mean,
                                    ffi::ResultBuffer<ffi::S32> metrics, ffi::ResultBuffer<ffi::F32> q_snap,
                                    ffi::ResultBuffer<ffi::F32> q_mean_snap, int64_t height, int64_t width,
                                    int64_t n_obstacles, int64_t motion, int64_t overlap, int64_t fma,
                                    int64_t isa, int64_t threads, int64_t sampling,
                                    int64_t blocked_threshold, int64_t random_init, int64_t n_actions,
                                    int64_t no_corner_cutting, int64_t walls, int64_t neighbours,
                                    int64_t minigrid) {
  if (height < 2 || width < 2 || height * width > 65535)
    return ffi::Error::InvalidArgument("grid_qlearning: height, width out of range");
  if (n_actions != 4 && n_actions != 8)
    return ffi::Error::InvalidArgument("grid_qlearning: n_actions must be 4 or 8");
  if (no_corner_cutting && (n_actions != 8 || sampling != kFull))
    return ffi::Error::InvalidArgument("grid_qlearning: no_corner_cutting needs 8 actions and full sampling");
  if (walls && motion != kTeleport)
    return ffi::Error::InvalidArgument("grid_qlearning: walls are for teleporting obstacles (a static map has its own)");
  const int64_t S = height * width, A = n_actions, NS = neighbours ? 16 * S : S;
  if (NS * A * 16 > INT32_MAX)
    return ffi::Error::InvalidArgument("grid_qlearning: the tables of 16 agents exceed 2**31 entries");
  if (motion != kStatic && motion != kTeleport && motion != kWander)
    return ffi::Error::InvalidArgument("grid_qlearning: motion must be 0 (static), 1 (teleport) or 2 (wander)");
  if (motion == kWander && (n_obstacles > kMaxWander || walls))
    return ffi::Error::InvalidArgument("grid_qlearning: wander takes at most 64 obstacles and no walls");
  if (sampling != kFull && sampling != kMarginal)
    return ffi::Error::InvalidArgument("grid_qlearning: sampling must be 0 (full) or 1 (marginal)");
  if (sampling == kMarginal && motion != kTeleport)
    return ffi::Error::InvalidArgument("grid_qlearning: marginal sampling needs motion 1 (teleport)");
  if (blocked_threshold < 0 || blocked_threshold > (int64_t)UINT32_MAX)
    return ffi::Error::InvalidArgument("grid_qlearning: blocked_threshold out of range");
  if (n_obstacles < 0 || n_obstacles >= S - 2 || (motion == kStatic && n_obstacles != 0) ||
      (motion == kTeleport && sampling == kFull && !overlap && n_obstacles > kMaxDistinct))
    return ffi::Error::InvalidArgument("grid_qlearning: n_obstacles out of range");
  if (isa < kAuto || isa > kAvx512) return ffi::Error::InvalidArgument("grid_qlearning: isa out of range");
  Problem p;
  if (auto err = bind_common(p, keys, fparams, iparams, epsilon, snapshots, q, q_mean, metrics, q_snap, q_mean_snap,
                             NS, A, (int)fma, (int)random_init);
      err.failure())
    return err;
  if ((motion == kStatic || walls) && (int64_t)map.element_count() != p.n_agents * S)
    return ffi::Error::InvalidArgument("grid_qlearning: inconsistent buffer sizes");
  for (int64_t a = 0; a < p.n_agents; ++a) {
    const int32_t* i = p.iparams + a * kIntParams;
    if (i[2] < 0 || i[2] >= S || i[3] < 0 || i[3] >= S || i[2] == i[3])
      return ffi::Error::InvalidArgument("grid_qlearning: start or goal out of range");
  }
  Config& c = p.cfg;
  c.height = (int)height;
  c.width = (int)width;
  c.n_obstacles = (int)n_obstacles;
  c.motion = (int)motion;
  c.overlap = (int)(overlap != 0);
  c.sampling = (int)sampling;
  c.blocked_threshold = (uint32_t)blocked_threshold;
  c.no_corner_cutting = (int)(no_corner_cutting != 0);
  c.walls = (int)(walls != 0);
  c.neighbours = (int)(neighbours != 0);
  c.minigrid = (int)(minigrid != 0);
  p.map = map.typed_data();
  p.thresholds = index_thresholds((uint32_t)(S - 2), (int)S + 2);
  return run_problem(p, (int)isa, (int)threads);
}


// tabular_qlearning: Q-learning on one tabular MDP (TabularTables) shared by the batch's agents.
static ffi::Error TabularQLearningImpl(ffi::Buffer<ffi::U32> keys, ffi::Buffer<ffi::F32> fparams,
                                       ffi::Buffer<ffi::S32> iparams, ffi::Buffer<ffi::F32> cdf,
                                       ffi::Buffer<ffi::F32> rewards, ffi::Buffer<ffi::S32> flags,
                                       ffi::Buffer<ffi::F32> epsilon, ffi::Buffer<ffi::S32> snapshots,
                                       ffi::ResultBuffer<ffi::F32> q, ffi::ResultBuffer<ffi::F32> q_mean,
                                       ffi::ResultBuffer<ffi::S32> metrics, ffi::ResultBuffer<ffi::F32> q_snap,
                                       ffi::ResultBuffer<ffi::F32> q_mean_snap, int64_t num_states,
                                       int64_t n_actions, int64_t fma, int64_t isa, int64_t threads,
                                       int64_t random_init) {
  const int64_t S = num_states, A = n_actions;
  if (S < 1 || A < 1 || A > kMaxTabularActions)
    return ffi::Error::InvalidArgument("tabular_qlearning: num_states >= 1 and 1 <= n_actions <= 8");
  if ((S * A + 1) * (S + 1) > INT32_MAX || S * A * S > INT32_MAX || S * A * 16 > INT32_MAX)
    return ffi::Error::InvalidArgument("tabular_qlearning: the MDP's tables exceed 2**31 entries");
  if (isa < kAuto || isa > kAvx512) return ffi::Error::InvalidArgument("tabular_qlearning: isa out of range");
  if ((int64_t)cdf.element_count() != (S * A + 1) * (S + 1) || (int64_t)rewards.element_count() != S * A * S ||
      (int64_t)flags.element_count() != S)
    return ffi::Error::InvalidArgument("tabular_qlearning: the MDP's tables have inconsistent sizes");
  Problem p;
  if (auto err = bind_common(p, keys, fparams, iparams, epsilon, snapshots, q, q_mean, metrics, q_snap, q_mean_snap,
                             S, A, (int)fma, (int)random_init);
      err.failure())
    return err;
  p.cfg.height = 1;
  p.cfg.width = (int)S;
  p.cfg.motion = kTabular;
  p.tab = TabularTables{cdf.typed_data(), rewards.typed_data(), flags.typed_data()};
  return run_problem(p, (int)isa, (int)threads);
}
}  // namespace jq

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxqnavGridQLearning, jq::GridQLearningImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::U32>>()  // keys [N, 2]
                                  .Arg<ffi::Buffer<ffi::F32>>()  // fparams [N, 8]
                                  .Arg<ffi::Buffer<ffi::S32>>()  // iparams [N, 4]
                                  .Arg<ffi::Buffer<ffi::U8>>()   // map [N, S] (static, walls) or [N, 1]
                                  .Arg<ffi::Buffer<ffi::F32>>()  // epsilon [N, E] (a schedule) or [0]
                                  .Arg<ffi::Buffer<ffi::S32>>()  // snapshots [n_snap] (episode counts)
                                  .Ret<ffi::Buffer<ffi::F32>>()  // q [N, S, A], or [0]: not returned
                                  .Ret<ffi::Buffer<ffi::F32>>()  // q_mean [N, S, A], or [0]: not tracked
                                  .Ret<ffi::Buffer<ffi::S32>>()  // metrics [N, E, 4]
                                  .Ret<ffi::Buffer<ffi::F32>>()  // q_snapshots [N, n_snap, S, A]
                                  .Ret<ffi::Buffer<ffi::F32>>()  // q_mean_snapshots [N, n_snap, S, A]
                                  .Attr<int64_t>("height")
                                  .Attr<int64_t>("width")
                                  .Attr<int64_t>("n_obstacles")
                                  .Attr<int64_t>("motion")
                                  .Attr<int64_t>("overlap")
                                  .Attr<int64_t>("fma")
                                  .Attr<int64_t>("isa")
                                  .Attr<int64_t>("threads")
                                  .Attr<int64_t>("sampling")            // 0 full, 1 marginal
                                  .Attr<int64_t>("blocked_threshold")  // marginal: uint32 threshold
                                  .Attr<int64_t>("random_init")         // Q init uniform in [low, high)
                                  .Attr<int64_t>("n_actions")           // 4 or 8
                                  .Attr<int64_t>("no_corner_cutting")   // diagonal_rule (8 actions)
                                  .Attr<int64_t>("walls")               // GridSpec.walls (teleport)
                                  .Attr<int64_t>("neighbours")          // observation cell+neighbours
                                  .Attr<int64_t>("minigrid"));          // wander_rule (wander)

XLA_FFI_DEFINE_HANDLER_SYMBOL(JaxqnavTabularQLearning, jq::TabularQLearningImpl,
                              ffi::Ffi::Bind()
                                  .Arg<ffi::Buffer<ffi::U32>>()  // keys [N, 2]
                                  .Arg<ffi::Buffer<ffi::F32>>()  // fparams [N, 10] (alpha, gamma, epsilon,
                                                                 // q_init_low; q_init_high at 8)
                                  .Arg<ffi::Buffer<ffi::S32>>()  // iparams [N, 4] (max_steps, limit)
                                  .Arg<ffi::Buffer<ffi::F32>>()  // cdf [S * A + 1, S + 1] (TabularTables)
                                  .Arg<ffi::Buffer<ffi::F32>>()  // rewards [S, A, S]
                                  .Arg<ffi::Buffer<ffi::S32>>()  // flags [S] (terminal 1, goal 2)
                                  .Arg<ffi::Buffer<ffi::F32>>()  // epsilon [N, E] (a schedule) or [0]
                                  .Arg<ffi::Buffer<ffi::S32>>()  // snapshots [n_snap] (episode counts)
                                  .Ret<ffi::Buffer<ffi::F32>>()  // q [N, S, A], or [0]: not returned
                                  .Ret<ffi::Buffer<ffi::F32>>()  // q_mean [N, S, A], or [0]: not tracked
                                  .Ret<ffi::Buffer<ffi::S32>>()  // metrics [N, E, 4]
                                  .Ret<ffi::Buffer<ffi::F32>>()  // q_snapshots [N, n_snap, S, A]
                                  .Ret<ffi::Buffer<ffi::F32>>()  // q_mean_snapshots [N, n_snap, S, A]
                                  .Attr<int64_t>("num_states")
                                  .Attr<int64_t>("n_actions")
                                  .Attr<int64_t>("fma")
                                  .Attr<int64_t>("isa")
                                  .Attr<int64_t>("threads")
                                  .Attr<int64_t>("random_init"));

// The kernel's word limit: `agents` lanes x `steps` agent-steps of `n_words` words each, in
// groups of lanes shared among `threads` threads (0: one per core) with the instruction set
// `isa` (0 auto); returns the folded words (a checksum), or 0 for bad arguments. Timed by
// jaxqnav.kernels.word_rate.
extern "C" uint32_t jaxqnav_word_probe(int64_t agents, int64_t steps, int n_words, int threads, int isa) {
  if (agents < 1 || steps < 1 || n_words < 1 || threads < 0 || isa < jq::kAuto || isa > jq::kAvx512) return 0;
  const int chosen = jq::choose_isa(isa);
  const int lanes = jq::lanes_of(chosen);
  const int64_t groups = (agents + lanes - 1) / lanes;
  if (threads == 0) threads = (int)std::max(1u, std::thread::hardware_concurrency());
  threads = (int)std::max<int64_t>(1, std::min<int64_t>(threads, groups));
  std::atomic<int64_t> next{0};
  std::atomic<uint32_t> folded{0};
  auto worker = [&]() {
    uint32_t acc = 0;
    for (int64_t g; (g = next.fetch_add(1)) < groups;) {
      switch (chosen) {
        case jq::kAvx512: acc ^= jq::avx512::word_probe(g * lanes, steps, n_words); break;
        case jq::kAvx2: acc ^= jq::avx2::word_probe(g * lanes, steps, n_words); break;
        default: acc ^= jq::portable::word_probe(g * lanes, steps, n_words); break;
      }
    }
    folded.fetch_xor(acc);
  };
  std::vector<std::thread> pool;
  for (int t = 1; t < threads; ++t) pool.emplace_back(worker);
  worker();
  for (auto& t : pool) t.join();
  return folded.load() | 1u;
}

// Which instruction set "auto" picks on this CPU (3 AVX-512, 2 AVX2, 1 portable), for reports.
extern "C" int jaxqnav_grid_qlearning_isa() { return jq::choose_isa(jq::kAuto); }
