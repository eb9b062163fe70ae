"""jaxqnav: tabular Q-learning navigation agents by the thousand in one JAX batch.

Public API (see the README for a tour)::

    env, params = jq.make("TeleportGrid-10x10")
    out = jq.train(env, params, jq.HParams(alpha=0.1), jax.random.key(0), num_episodes=2000)
    ds = jq.sweep(env, params, grid={"alpha": [0.1, 0.5]}, num_seeds=100, num_episodes=500)
"""

from ._devices import configure_host_devices as _configure_host_devices

_configure_host_devices()

from .envs import GridParams, GridSpec, GridState, GridWorld, make, registered  # noqa: E402
from .hparams import HParams  # noqa: E402
from .train import TrainOutput, train  # noqa: E402
from .sweep import run_batch, seed_key, sweep  # noqa: E402
from .evaluate import EvalResult, evaluate, rollout  # noqa: E402
from .heatmap import success_heatmap  # noqa: E402
from .results import load  # noqa: E402
from .summary import summarize  # noqa: E402
from . import planning  # noqa: E402

__version__ = "0.1.0"

__all__ = [
    "EvalResult",
    "GridParams",
    "GridSpec",
    "GridState",
    "GridWorld",
    "HParams",
    "TrainOutput",
    "make",
    "evaluate",
    "load",
    "registered",
    "planning",
    "rollout",
    "run_batch",
    "seed_key",
    "success_heatmap",
    "summarize",
    "sweep",
    "train",
]
