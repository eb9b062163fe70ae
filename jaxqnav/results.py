"""Sweep results on disk: a manifest, checksummed chunk files, resume and merge.

A persisted sweep lives in one folder::

    DIR/sweep.json                 manifest: the full config, the chunk plan
    DIR/chunks/chunk-00003.nc      agents [start, stop) of chunk 3 (netCDF4)
    DIR/chunks/chunk-00003.nc.sha256   its checksum; written last

Agents are numbered in (configuration, seed) C-order; chunk ``i`` holds the
contiguous agents ``[i * chunk_agents, (i + 1) * chunk_agents)``. Every file
is written to a temporary name in its folder and renamed, and a chunk counts
as finished only when its checksum file exists and matches the bytes of its
data file, so an interrupted write (``kill -9``, a full disk, a power cut)
leaves at worst a chunk that is computed again. A corrupt chunk (checksum
mismatch) is reported and re-run on resume, and refused by :func:`load`.

Why netCDF (not zarr): ``netCDF4`` is a single well-kept wheel, a chunk is
one self-describing file that any netCDF tool reads, and xarray writes and
reads it without extra dependencies; zarr's strength (many small objects,
parallel writers into one array) is not needed when every chunk is its own
file.

Several processes (``jax.distributed`` hosts, or any job array) share one
folder: process ``p`` of ``n`` runs the chunks ``i`` with ``i % n == p`` and
writes only those files; the manifest is identical for all of them. One
:func:`load` merges every chunk, from one folder or from several.
"""

from __future__ import annotations

import errno
import hashlib
import json
import os
import shutil
import warnings
from typing import Sequence

import numpy as np

# The atomic writers live in jaxqnav.files; they are re-exported here for the
# scripts and the CLI (jaxqnav.results.save_netcdf, write_atomic).
from .files import create_exclusive, save_netcdf, write_atomic

__all__ = ["FORMAT", "ENV_ATTRS", "SweepStore", "assemble_dataset", "chunk_plan", "finished_result", "load",
           "make_from", "my_chunks", "save_netcdf", "stored_digest", "write_atomic"]

FORMAT = "jaxqnav-sweep/1"
MANIFEST = "sweep.json"
CHUNKS = "chunks"
METRICS = ("return", "length", "success", "collisions")
PER_AGENT = ("greedy_success", "greedy_success_mean")  # one value per agent: the test phase
_LONG_NAMES = {
    "greedy_success": "P(greedy policy of the last Q-table reaches the goal within max_steps), after training",
    "greedy_success_mean": "P(greedy policy of the averaged Q-table reaches the goal within max_steps), "
                           "after training",
    "return": "undiscounted episode return",
    "length": "episode length (steps)",
    "success": "reached the goal",
    "collisions": "collisions in the episode",
    "q": "final Q-table",
    "q_mean": "running mean of the per-episode Q-tables",
}
# The Dataset attributes that describe its environment (stable: jq.make_from
# and the CLI rebuild the env from them). "env": the registry id (or the
# env's name); "env_class": "module:qualname" of the env class; "env_spec":
# JSON of the spec dataclass; "env_params": JSON of every params field (the
# base params; swept fields are coordinates).
ENV_ATTRS = ("env", "env_class", "env_spec", "env_params")
# Manifest keys that must agree for a folder to be resumed (everything that
# changes a result).
CONFIG_KEYS = ("env", "env_spec", "env_params", "base_hparams", "grid_names", "grid_values", "num_seeds",
               "num_episodes", "keep_q", "root_key_data", "root_key_impl", "jaxqnav_version", "jax_version",
               "backend", "per_seed_params", "greedy_success")


def config_digest(manifest: dict) -> str:
    """sha256 of everything that fixes a chunk's content: the config keys
    and the chunk plan. Stored in the manifest and in every chunk's checksum
    file, so a chunk of another sweep is never taken for one of this one."""
    # (per_seed_params only when present, so older sweeps keep their digest)
    keyed = {k: manifest.get(k) for k in CONFIG_KEYS + ("chunk_agents", "num_agents")
             if k != "per_seed_params" or manifest.get(k) is not None}
    return hashlib.sha256(json.dumps(keyed, sort_keys=True).encode()).hexdigest()


def _read_manifest(path: str) -> dict:
    try:
        with open(path) as f:
            stored = json.load(f)
    except (OSError, ValueError) as err:
        raise ValueError(f"{path} is not a readable jaxqnav manifest ({err})") from None
    if not isinstance(stored, dict) or stored.get("format") != FORMAT:
        raise ValueError(f"{path} is not a jaxqnav sweep manifest (format {FORMAT!r})")
    return stored


def _sha256(path: str) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 22), b""):
            digest.update(block)
    return digest.hexdigest()


def _differences(stored: dict, wanted: dict) -> list[str]:
    out = []
    for k in CONFIG_KEYS:
        if stored.get(k) != wanted.get(k):
            a, b = json.dumps(stored.get(k)), json.dumps(wanted.get(k))
            short = lambda s: s if len(s) <= 60 else s[:57] + "..."  # noqa: E731
            out.append(f"{k}: {short(a)} on disk vs {short(b)} now")
    return out


class SweepStore:
    """The folder of one persisted sweep (see the module docstring).

    Use :meth:`open` (validates and creates), then :meth:`is_done`,
    :meth:`write_chunk`, :meth:`missing` and :meth:`load`.
    """

    def __init__(self, folder: str, manifest: dict):
        self.folder = folder
        self.manifest = manifest

    # ------------------------------------------------------------ creation
    @classmethod
    def open(cls, folder: str, manifest: dict, overwrite: bool = False) -> "SweepStore":
        """Open ``folder`` for the sweep described by ``manifest``.

        A new or empty folder is initialised; a folder holding the same
        config is resumed (its stored chunk plan wins over the one in
        ``manifest``, so a different memory budget cannot move chunk
        boundaries); anything else raises ``ValueError`` unless
        ``overwrite`` (which deletes only jaxqnav's own files: the
        manifest, ``chunks/``, ``sweep.nc`` and ``sweep.png``).

        Raises:
          ValueError: a different sweep (naming what differs) or foreign
            files in the folder.
          OSError: the folder cannot be created or written.
        """
        try:
            os.makedirs(folder, exist_ok=True)
        except OSError as err:
            raise OSError(err.errno, f"out: cannot create {folder!r}: {err.strerror}") from None
        if not os.path.isdir(folder) or not os.access(folder, os.W_OK | os.X_OK):
            raise OSError(errno.EACCES, f"out: {folder!r} is not a writable folder")
        path = os.path.join(folder, MANIFEST)
        chunks = os.path.join(folder, CHUNKS)
        manifest = dict(manifest, config_digest=config_digest(manifest))
        try:
            if overwrite:
                # chunks first: an interrupted overwrite must not leave old
                # chunks beside no manifest
                if os.path.isdir(chunks):
                    shutil.rmtree(chunks)
                for name in (MANIFEST, "sweep.nc", "sweep.png"):
                    if os.path.exists(os.path.join(folder, name)):
                        os.remove(os.path.join(folder, name))
            if not os.path.exists(path):
                if os.path.exists(os.path.join(folder, "sweep.nc")) or (
                        os.path.isdir(chunks) and any(not n.startswith(".tmp-") for n in os.listdir(chunks))):
                    raise ValueError(f"out: {folder!r} holds sweep results without a jaxqnav manifest; use another "
                                     "folder or overwrite (--overwrite) to replace them")
                create_exclusive(path, lambda p: _write_json(p, manifest))
            # Whoever created it (this process or another one sharing the
            # folder), the manifest on disk is the plan every process follows.
            try:
                stored = _read_manifest(path)
            except ValueError as err:
                raise ValueError(f"out: {err}; use overwrite (--overwrite) to start again") from None
            diffs = _differences(stored, manifest)
            if diffs or stored.get("config_digest") != config_digest(stored):
                raise ValueError(f"out: {folder!r} holds a different sweep ({'; '.join(diffs) or 'digest'}); "
                                 "use another folder or overwrite (--overwrite) to replace it")
            store = cls(folder, stored)
            os.makedirs(store.chunk_folder, exist_ok=True)
        except OSError as err:
            raise OSError(err.errno, f"out: cannot prepare {folder!r}: {err.strerror or err}") from None
        return store

    # ----------------------------------------------------------- the plan
    @property
    def chunk_folder(self) -> str:
        return os.path.join(self.folder, CHUNKS)

    @property
    def num_chunks(self) -> int:
        return int(self.manifest["num_chunks"])

    def bounds(self, i: int) -> tuple[int, int]:
        """Agents ``[start, stop)`` of chunk ``i``."""
        size, n = int(self.manifest["chunk_agents"]), int(self.manifest["num_agents"])
        return i * size, min(n, (i + 1) * size)

    def chunk_path(self, i: int) -> str:
        return os.path.join(self.chunk_folder, f"chunk-{i:05d}.nc")

    def is_done(self, i: int, repair: bool = False) -> bool:
        """Chunk ``i`` is on disk with a matching checksum. With ``repair``,
        a corrupt chunk is reported (warning) and deleted, to be re-run."""
        path = self.chunk_path(i)
        if not (os.path.exists(path) and os.path.exists(path + ".sha256")):
            return False
        with open(path + ".sha256") as f:
            words = f.read().split()
        # "<sha256 of the file>  <file name>  <config digest>"
        expected = words[0] if words else ""
        digest = words[2] if len(words) > 2 else ""
        if _sha256(path) == expected and digest == self.manifest["config_digest"]:
            return True
        if repair:
            why = "checksum mismatch (corrupt chunk)" if _sha256(path) != expected else "a chunk of another sweep"
            warnings.warn(f"{path}: {why}; it will be computed again", stacklevel=2)
            os.remove(path)
            os.remove(path + ".sha256")
        return False

    def missing(self) -> list[int]:
        return [i for i in range(self.num_chunks) if not self.is_done(i)]

    # ------------------------------------------------------------ claims
    def _claim_path(self, i: int) -> str:
        return self.chunk_path(i) + ".claim"

    def claim(self, i: int) -> bool:
        """Claim chunk ``i`` for this process (an exclusively created ``chunk-i.nc.claim``
        holding the host name and process id), so that two runs sharing the folder split
        the chunks instead of both computing each. A claim whose process is gone (same
        host, no such pid) is taken over. False: another live run holds it."""
        import socket

        path = self._claim_path(i)
        me = f"{socket.gethostname()} {os.getpid()}\n"
        for _ in range(2):
            try:
                fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o644)
            except FileExistsError:
                if self.claim_alive(i):
                    return False
                try:  # a stale claim: its run died; remove it and try once more
                    os.remove(path)
                except FileNotFoundError:
                    pass
                continue
            with os.fdopen(fd, "w") as f:
                f.write(me)
            return True
        return False

    def claim_alive(self, i: int) -> bool:
        """Whether chunk ``i``'s claim belongs to a running process (on another host: assumed
        so, as long as its file exists)."""
        import socket

        try:
            with open(self._claim_path(i)) as f:
                host, pid = f.read().split()
        except (OSError, ValueError):
            return os.path.exists(self._claim_path(i))
        if host != socket.gethostname():
            return True
        if int(pid) == os.getpid():
            return True
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            return False
        except PermissionError:
            return True
        return True

    def release(self, i: int) -> None:
        """Drop this process's claim of chunk ``i`` (after writing it, or when interrupted)."""
        try:
            os.remove(self._claim_path(i))
        except FileNotFoundError:
            pass

    # ------------------------------------------------------------ writing
    def write_chunk(self, i: int, results: dict) -> None:
        """Write chunk ``i`` (a dict of arrays with leading axis = its agents)
        atomically, then its checksum.

        Raises:
          OSError: the write failed (e.g. disk full); nothing half-written is
            left and every finished chunk is kept, so the same sweep resumes.
        """
        import xarray as xr

        start, stop = self.bounds(i)
        dims = {k: ("agent", "episode") if k in METRICS else ("agent",) if k in PER_AGENT else
                ("agent", "state", "action") for k in results}
        ds = xr.Dataset({k: (dims[k], np.asarray(v)) for k, v in results.items()},
                        coords={"agent": np.arange(start, stop)},
                        attrs={"format": FORMAT, "chunk": i, "start": start, "stop": stop,
                               "config_digest": self.manifest["config_digest"]})
        encoding = {k: {"zlib": True, "complevel": 1} for k in ds.data_vars}
        path = self.chunk_path(i)
        try:
            write_atomic(path, lambda p: ds.to_netcdf(p, engine="netcdf4", encoding=encoding))
            line = f"{_sha256(path)}  {os.path.basename(path)}  {self.manifest['config_digest']}\n"
            write_atomic(path + ".sha256", lambda p: _write_text(p, line))
        except (OSError, RuntimeError) as err:  # netCDF4 reports failed writes as RuntimeError
            code = getattr(err, "errno", None) or errno.EIO
            raise OSError(code, f"could not write chunk {i} to {self.chunk_folder}: "
                                f"{getattr(err, 'strerror', None) or err}; the {self.num_chunks - len(self.missing())} "
                                     "finished chunks are kept: fix the cause and run the same sweep again "
                                     "to resume") from None

    def _read(self, i: int) -> dict:
        import xarray as xr

        with xr.open_dataset(self.chunk_path(i), engine="netcdf4") as ds:
            return {k: ds[k].values for k in ds.data_vars}

    # ------------------------------------------------------------ loading
    def load(self, chunk_sources: dict | None = None):
        """The merged ``xarray.Dataset`` (raises ``ValueError`` naming the
        missing or corrupt chunks). ``chunk_sources``: chunk index -> the
        store holding a checked copy of it (default: this store's chunks
        that pass :meth:`is_done`)."""
        if chunk_sources is None:
            chunk_sources = {i: self for i in range(self.num_chunks) if self.is_done(i)}
        sources = chunk_sources
        absent = [i for i in range(self.num_chunks) if i not in sources]
        if absent:
            listed = ", ".join(map(str, absent[:10])) + (" ..." if len(absent) > 10 else "")
            raise ValueError(f"{self.folder}: {len(absent)} of {self.num_chunks} chunks missing or corrupt "
                             f"({listed}); run the sweep (all its processes) to finish them, or, where its processes "
                             "wrote to separate folders, load them together (jq.load([DIR1, DIR2]); jaxqnav "
                             "summarize DIR1 DIR2)")
        m = self.manifest
        n, e = int(m["num_agents"]), int(m["num_episodes"])
        arrays = {k: np.empty((n, e), d) for k, d in
                  (("return", np.float32), ("length", np.int32), ("success", bool), ("collisions", np.int32))}
        if m["keep_q"]:
            for k in ("q", "q_mean"):
                arrays[k] = np.empty((n, int(m["num_states"]), len(m["action_names"])), np.float32)
        if m.get("greedy_success", "off") != "off":
            for k in PER_AGENT:
                arrays[k] = np.empty(n, np.float32)
        for i in range(self.num_chunks):
            start, stop = self.bounds(i)
            part = sources[i]._read(i)  # checked above
            for k in arrays:
                arrays[k][start:stop] = part[k]
        return assemble_dataset(m, arrays)


def _write_json(path: str, obj) -> None:
    with open(path, "w") as f:
        json.dump(obj, f, indent=1, sort_keys=True)
        f.write("\n")


def _write_text(path: str, text: str) -> None:
    with open(path, "w") as f:
        f.write(text)


def assemble_dataset(manifest: dict, arrays: dict):
    """The labeled Dataset of a sweep from its manifest and flat agent arrays
    (leading axis = agents in (configuration, seed) order). The in-memory and
    the on-disk paths both build their result here, so they agree exactly."""
    import xarray as xr

    names = list(manifest["grid_names"])
    values = manifest["grid_values"]
    num_seeds, num_episodes = int(manifest["num_seeds"]), int(manifest["num_episodes"])
    shape = tuple(len(v) for v in values) + (num_seeds,)
    coords = {n: list(v) for n, v in zip(names, values)}
    coords["seed"] = np.arange(num_seeds)
    coords["episode"] = np.arange(num_episodes)
    dims = tuple(names) + ("seed",)
    data_vars = {k: (dims + ("episode",), arrays[k].reshape(shape + (num_episodes,))) for k in METRICS}
    if "q" in arrays:
        coords["state"] = np.arange(int(manifest["num_states"]))
        coords["action"] = list(manifest["action_names"])
        for k in ("q", "q_mean"):
            data_vars[k] = (dims + ("state", "action"), arrays[k].reshape(shape + arrays[k].shape[1:]))
    per_seed = {}
    for name, value in (manifest.get("per_seed_params") or {}).items():
        arr = np.asarray(value)
        extra = ("row", "col") if name == "obstacle_map" else tuple(f"{name}_{i}" for i in range(arr.ndim - 1))
        per_seed[name] = (("seed",) + extra, arr)
    for k in PER_AGENT:
        if k in arrays:
            data_vars[k] = (dims, arrays[k].reshape(shape))
    attrs = {k: manifest[k] for k in manifest["attrs_keys"]}
    ds = xr.Dataset(data_vars=data_vars, coords=coords, attrs=attrs)
    for k in ds.data_vars:
        ds[k].attrs["long_name"] = _LONG_NAMES[k]
        if k in PER_AGENT:
            ds[k].attrs["method"] = manifest["greedy_success"]
    for name, (dims_k, arr) in per_seed.items():
        ds[name] = (dims_k, arr)
        ds[name].attrs["long_name"] = f"per-seed env param {name} (seed s ran with params.{name} = this[s])"
    return ds


def load(path: str | os.PathLike | Sequence[str | os.PathLike]):
    """Load sweep results as an ``xarray.Dataset``.

    Args:
      path: a results file (``sweep.nc`` or any netCDF file jaxqnav wrote),
        a sweep folder (``jaxqnav sweep --out DIR``: its chunk files are
        merged and checked), or a list of folders of the same sweep (e.g.
        one per host, each holding that host's chunks).

    Raises:
      ValueError: a folder without a manifest, folders of different sweeps,
        or chunks missing or corrupt (named).
      FileNotFoundError: nothing at ``path``.
    """
    import xarray as xr

    paths = [os.fspath(p) for p in path] if isinstance(path, (list, tuple)) else [os.fspath(path)]
    if not paths:
        raise ValueError("load: no path given")
    if len(paths) == 1 and os.path.isfile(paths[0]):
        return xr.load_dataset(paths[0], engine="netcdf4")
    stores = []
    for p in paths:
        if not os.path.exists(p):
            raise FileNotFoundError(f"load: {p!r} does not exist")
        manifest_path = os.path.join(p, MANIFEST)
        if not os.path.isfile(manifest_path):
            raise ValueError(f"load: {p!r} is not a sweep folder (no {MANIFEST}); a results file is loaded on "
                             "its own")
        try:
            stores.append(SweepStore(p, _read_manifest(manifest_path)))
        except ValueError as err:
            raise ValueError(f"load: {err}") from None
    first = stores[0]
    for other in stores[1:]:
        diffs = _differences(other.manifest, first.manifest) + (
            ["chunk plan"] if other.manifest["chunk_agents"] != first.manifest["chunk_agents"] else [])
        if diffs:
            raise ValueError(f"load: {other.folder!r} and {first.folder!r} hold different sweeps "
                             f"({'; '.join(diffs)})")
    sources = {}
    for i in range(first.num_chunks):
        for store in stores:
            if store.is_done(i):
                sources[i] = store
                break
    return first.load(sources)


def finished_result(folder: str | os.PathLike, manifest: dict) -> str | None:
    """``folder/sweep.nc`` when ``folder`` holds the sweep of ``manifest``
    (every config key equal) and that file is its finished, merged result
    (its ``config_digest`` attribute is the one of the manifest on disk);
    None otherwise. Reads the manifest and the file's attributes only, so
    it costs milliseconds; nothing is checked or computed again."""
    folder = os.fspath(folder)
    path, nc = os.path.join(folder, MANIFEST), os.path.join(folder, "sweep.nc")
    if not (os.path.isfile(path) and os.path.isfile(nc)):
        return None
    try:
        stored = _read_manifest(path)
    except ValueError:
        return None
    if _differences(stored, manifest) or stored.get("config_digest") != config_digest(stored):
        return None
    try:  # netCDF4 directly: reading one attribute needs no xarray (a second of imports)
        import netCDF4

        with netCDF4.Dataset(nc, "r") as handle:
            digest = handle.getncattr("config_digest") if "config_digest" in handle.ncattrs() else None
    except (OSError, ValueError, RuntimeError):
        return None
    return nc if digest == stored["config_digest"] else None


def stored_digest(folder: str | os.PathLike) -> str | None:
    """The ``config_digest`` of the manifest in ``folder`` (None if absent)."""
    try:
        return _read_manifest(os.path.join(os.fspath(folder), MANIFEST)).get("config_digest")
    except ValueError:
        return None
def env_attrs(env, params) -> dict:
    """The :data:`ENV_ATTRS` of a run of ``env`` with ``params`` (JSON strings),
    from which :func:`make_from` rebuilds them."""
    import dataclasses

    def default(o):
        if hasattr(o, "tolist"):
            return o.tolist()
        return str(o)

    def as_json(obj):
        return json.dumps(obj, default=default, sort_keys=True)

    return {
        "env": getattr(env, "name", type(env).__name__),
        "env_class": f"{type(env).__module__}:{type(env).__qualname__}",
        "env_spec": as_json(dataclasses.asdict(env.spec)) if dataclasses.is_dataclass(getattr(env, "spec", None))
        else "",
        "env_params": as_json({f.name: np.asarray(getattr(params, f.name)) for f in dataclasses.fields(params)}),
    }


def make_from(ds):
    """The environment and params a sweep ran, rebuilt from its Dataset.

    Reads the attributes :data:`ENV_ATTRS` (every sweep Dataset and sweep
    folder manifest carries them): the env class (``env_class``, or the
    registry's class for the id ``env``), its spec (``env_spec``) and its
    params (``env_params``, validated again by ``env.make_params``). A scalar
    coordinate that names a params field (a cell selected with
    ``ds.sel(reward_step=-0.05)``) replaces that field, so a selected cell
    gives that cell's params.

    Args:
      ds: an ``xarray.Dataset`` from :func:`jaxqnav.sweep` or :func:`load`
        (or a sweep manifest dict).

    Returns:
      ``(env, params)``, equal to the ones the sweep was given.

    Raises:
      ValueError: the attributes are missing or do not rebuild an env
        (naming the attribute), or the env class is neither registered nor
        in an imported module.
    """
    import dataclasses
    import sys

    attrs = ds if isinstance(ds, dict) else getattr(ds, "attrs", None)
    if attrs is None:
        raise ValueError(f"ds: expected a sweep Dataset, got {type(ds).__name__}")
    missing = [k for k in ("env", "env_spec", "env_params") if not attrs.get(k)]
    if missing:
        raise ValueError(f"ds: attributes {missing} are missing, so the environment cannot be rebuilt "
                         "(not a jaxqnav sweep Dataset?)")
    from .envs import registry
    from .envs.grid import GridWorld

    env_id = str(attrs["env"])
    name = attrs.get("env_class")
    if name:
        module, _, qualname = str(name).partition(":")
        if module not in sys.modules:
            raise ValueError(f"env_class: {name!r} is in module {module!r}, which is not imported; import it "
                             "first (make_from imports nothing a file names)")
        env_class = sys.modules[module]
        for part in qualname.split("."):
            env_class = getattr(env_class, part, None)
        if env_class is None:
            raise ValueError(f"env_class: {name!r} not found")
    elif env_id in registry.aliases() or env_id in registry.registered():
        env_id = registry.resolve(env_id)  # files written before ids had versions name the alias
        env_class = GridWorld if env_id == registry.GRID_ID else registry._REGISTRY[env_id][0]
    else:
        raise ValueError(f"env: {env_id!r} is not a registered id and the Dataset has no env_class attribute")
    spec_class = getattr(env_class, "spec_class", None)
    if spec_class is None:
        spec_class = type(next(f for f in dataclasses.fields(env_class) if f.name == "spec").default)
    try:
        spec = spec_class(**_tuples(json.loads(attrs["env_spec"])))
        env = env_class(spec, name=env_id)
        params = env.make_params(**json.loads(attrs["env_params"]))
    except (TypeError, ValueError) as err:
        raise ValueError(f"env_spec/env_params: they do not rebuild {env_id!r}: {err}") from None
    coords = getattr(ds, "coords", {})
    fields = {f.name for f in dataclasses.fields(params)}
    cell = {k: v for k, v in coords.items() if k in fields and np.ndim(v) == 0}
    if cell:
        params = params.replace(**{k: np.asarray(v.values, np.asarray(getattr(params, k)).dtype)
                                   for k, v in cell.items()})
        env.validate_params(params)
    return env, params


def _tuples(value):
    """JSON lists back to tuples (spec dataclasses are hashable)."""
    if isinstance(value, list):
        return tuple(_tuples(v) for v in value)
    if isinstance(value, dict):
        return {k: _tuples(v) for k, v in value.items()}
    return value


def chunk_plan(num_agents: int, chunk_agents: int) -> int:
    """Number of chunks of ``chunk_agents`` agents covering ``num_agents``."""
    return -(-num_agents // chunk_agents)


def my_chunks(num_chunks: int, process_index: int, process_count: int) -> list[int]:
    """The chunks process ``process_index`` of ``process_count`` runs:
    ``i % process_count == process_index`` (interleaved, so processes get
    equal shares of every part of the grid)."""
    return [i for i in range(num_chunks) if i % process_count == process_index]
