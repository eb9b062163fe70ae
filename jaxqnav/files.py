"""Writing files atomically: never a half-written file at its final name.

A file is written to a temporary name in its own folder, flushed to disk,
given the usual permissions and renamed over the target (a rename within a
folder is atomic on POSIX), then the folder entry is flushed. An interrupted
write (an exception, ``kill -9``, a full disk) leaves the old file or none,
never a truncated one. Used by every results file jaxqnav writes: sweep
chunks and manifests (:mod:`jaxqnav.results`), the CLI's and the scripts'
netCDF files, figures (:func:`jaxqnav.plotting.save_figure`).
"""

from __future__ import annotations

import os
import tempfile

__all__ = ["write_atomic", "save_netcdf", "create_exclusive", "fsync"]


def _written_temp(path: str, write) -> str:
    """``write(tmp)`` on a new temporary file beside ``path``, flushed to disk
    and given the usual permissions; returns its name (removed on error)."""
    folder = os.path.dirname(os.path.abspath(path))
    fd, tmp = tempfile.mkstemp(dir=folder, prefix=".tmp-", suffix=os.path.splitext(path)[1])
    os.close(fd)
    try:
        write(tmp)
        fsync(tmp)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
    except BaseException:
        os.remove(tmp)
        raise
    return tmp


def write_atomic(path: str, write) -> None:
    """Call ``write(tmp)`` on a temporary file beside ``path``, then rename it
    to ``path``. On any error the temporary file is removed and the error
    re-raised (``path`` is never left half-written)."""
    tmp = _written_temp(path, write)
    try:
        os.replace(tmp, path)
        fsync(os.path.dirname(os.path.abspath(path)))
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)


def save_netcdf(ds, path: str, compress: bool = True, command: str | None = None) -> None:
    """Write an ``xarray.Dataset`` to ``path`` (netCDF4, zlib level 4 when
    ``compress``) atomically, self-described (:func:`jaxqnav.metadata.describe`:
    units, long names, ``Conventions``, ``history`` with ``command`` or the
    process's command line, versions and git revision)."""
    from .metadata import describe

    ds = describe(ds, command)
    encoding = {name: {"zlib": True, "complevel": 4} for name in ds.data_vars} if compress else None
    write_atomic(path, lambda p: ds.to_netcdf(p, engine="netcdf4", encoding=encoding))


def fsync(path: str) -> None:
    """Flush a file's (or a folder's) data to disk, where the OS allows it."""
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def create_exclusive(path: str, write) -> bool:
    """Write ``path`` atomically unless it exists; False if another process
    created it first (a hard link never replaces an existing file)."""
    tmp = _written_temp(path, write)
    try:
        try:
            os.link(tmp, path)
        except FileExistsError:
            return False
        fsync(os.path.dirname(os.path.abspath(path)))
        return True
    finally:
        os.remove(tmp)
