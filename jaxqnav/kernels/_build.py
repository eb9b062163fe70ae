"""Compiling the native kernel: the standard library only, so that ``setup.py`` (at
``pip install``, before jax is installed) and :mod:`jaxqnav.kernels` (on first use) share it.

A build is named by a digest of the kernel's sources and flags (``sources_digest``) and of the
FFI headers it was compiled against (``headers_digest``); :mod:`jaxqnav.kernels` loads the
library built at install time only when both digests match what it would build now.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCES = ("grid_qlearning.cc", "grid_qlearning_lanes.inc", "tabular_qlearning_lanes.inc")
CXXFLAGS = ("-O3", "-std=c++17", "-fPIC", "-shared", "-ffp-contract=off", "-pthread", "-Wno-psabi")
VENDORED_INCLUDE = HERE / "include"  # the XLA FFI headers of jaxlib 0.10.2 (include/README.md)
INSTALLED_NAME = "grid_qlearning_installed.so"  # built by setup.py beside this file
INSTALLED_INFO = "grid_qlearning_installed.json"  # its digests


def compiler() -> str | None:
    return os.environ.get("CXX") or shutil.which("g++")


def sources_digest(flags=CXXFLAGS) -> str:
    digest = hashlib.sha256()
    for name in SOURCES:
        digest.update((HERE / name).read_bytes())
    digest.update("\0".join(flags).encode())
    return digest.hexdigest()


def headers_digest(include_dir) -> str:
    """sha256 over the FFI headers' relative paths and bytes (an absent folder: '')."""
    root = Path(include_dir) / "xla" / "ffi" / "api"
    if not root.is_dir():
        return ""
    digest = hashlib.sha256()
    for path in sorted(root.glob("*.h")):
        digest.update(path.name.encode() + b"\0" + path.read_bytes())
    return digest.hexdigest()


def compile_library(out: Path, include_dir, flags=CXXFLAGS, cxx: str | None = None) -> None:
    """Compile the kernel into ``out`` (atomically); raises RuntimeError with the reason."""
    cxx = cxx or compiler()
    if cxx is None:
        raise RuntimeError("no C++ compiler (g++ not on PATH and $CXX unset)")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(suffix=".so", dir=out.parent)
    os.close(fd)
    cmd = [cxx, *flags, f"-I{include_dir}", str(HERE / SOURCES[0]), "-o", tmp]
    try:
        done = subprocess.run(cmd, capture_output=True, text=True, timeout=600)
    except (OSError, subprocess.SubprocessError) as e:
        os.unlink(tmp)
        raise RuntimeError(f"building the kernel failed: {e}") from None
    if done.returncode != 0:
        os.unlink(tmp)
        raise RuntimeError(f"building the kernel failed ({' '.join(cmd)}):\n{done.stderr[-2000:]}")
    os.replace(tmp, out)  # atomic: concurrent builders agree


def build_installed(package_dir) -> str:
    """``setup.py``'s step: compile the kernel against the vendored headers into
    ``package_dir`` (the built ``jaxqnav/kernels``) with its digests; returns a one-line
    report. Never raises: without a compiler the install goes on and the kernel is built
    on first use (or the JAX path runs)."""
    package_dir = Path(package_dir)
    try:
        compile_library(package_dir / INSTALLED_NAME, VENDORED_INCLUDE)
    except Exception as e:  # noqa: BLE001 - any failure leaves the kernel to first use
        return f"jaxqnav: the native kernel was not built at install ({e}); it is built on first use if it can be"
    info = dict(sources=sources_digest(), headers=headers_digest(VENDORED_INCLUDE))
    (package_dir / INSTALLED_INFO).write_text(json.dumps(info))
    return f"jaxqnav: built the native kernel {package_dir / INSTALLED_NAME}"


def installed_library(include_dir) -> tuple[Path | None, str]:
    """The library built at install, if it matches these sources and the FFI headers in
    ``include_dir``; else ``(None, why not)``."""
    lib, info = HERE / INSTALLED_NAME, HERE / INSTALLED_INFO
    if not lib.exists() or not info.exists():
        return None, "no kernel was built at install"
    try:
        recorded = json.loads(info.read_text())
    except (OSError, ValueError) as e:
        return None, f"the install's build record is unreadable: {e}"
    if recorded.get("sources") != sources_digest():
        return None, "the kernel built at install is of other sources"
    if recorded.get("headers") != headers_digest(include_dir):
        return None, "the kernel built at install used other FFI headers than the installed jaxlib's"
    return lib, ""
