"""Result folders that stay consistent under crashes, kills and concurrent writers.

- :class:`RunFolder` claims ``parent/<run-id>`` atomically at the start (an
  empty folder made with ``mkdir``, which fails if the name exists), writes
  into ``parent/.tmp-<run-id>-<pid>`` and renames that over the empty claim
  when complete (``rename(2)`` replaces an empty directory atomically).
- A ``.tmp-*`` folder left by a SIGKILL names its maker in ``claim.json``;
  :func:`remove_stale_tmp` removes it (and its empty claim) only once that
  process is gone, so a concurrent run is never disturbed.
- :class:`FolderLock` is an ``fcntl.flock`` on ``<folder>/.lock``: one
  sweep or experiment per output folder; the kernel drops the lock when its
  holder dies, so a killed run leaves no stale lock.
- :func:`run_key` fingerprints what a run's results depend on (the resolved
  config, the SUMO inputs, the package's source), so a folder is reused only
  if nothing behind it changed; :func:`move_aside` keeps what no longer
  matches under ``stale/`` instead of deleting it.
"""

from __future__ import annotations

import errno
import fcntl
import functools
import hashlib
import json
import os
import shutil
import socket
import sys
import time
from pathlib import Path

import tomli_w

from dynaroute_sumo.config import ConfigError, ScenarioConfig, check_name, to_toml_dict

TMP_PREFIX = ".tmp-"
CLAIM_FILE = "claim.json"
RUN_KEY_FILE = "run_key.txt"


def ensure_folder(folder: Path, what: str = "--out") -> Path:
    """Create ``folder`` (and parents) or raise a one-line ConfigError saying why not."""
    folder = Path(folder)
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError:
        raise ConfigError(folder, what, "expected a folder, got a file") from None
    except NotADirectoryError:
        raise ConfigError(folder, what, "expected a folder, but a parent is a file") from None
    except OSError as exc:
        raise ConfigError(folder, what, f"cannot create the folder: {exc.strerror}") from None
    if not os.access(folder, os.W_OK | os.X_OK):
        raise ConfigError(folder, what, "expected a writable folder (permission denied)")
    return folder


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # exists, owned by someone else
        return True
    return True


def remove_stale_tmp(parent: Path) -> list[Path]:
    """Remove the ``.tmp-*`` folders in ``parent`` whose maker (on this host) is gone.

    A ``.tmp-*`` folder without ``claim.json`` is being created right now, or
    was made by another host: left alone.
    """
    removed = []
    for tmp in Path(parent).glob(f"{TMP_PREFIX}*"):
        try:
            claim = json.loads((tmp / CLAIM_FILE).read_text())
        except (OSError, ValueError):
            continue
        if claim.get("host") != socket.gethostname() or _alive(int(claim.get("pid", 0))):
            continue
        shutil.rmtree(tmp, ignore_errors=True)
        try:  # its claim on the final name, still empty
            (Path(parent) / claim["run_id"]).rmdir()
        except OSError:
            pass
        removed.append(tmp)
    return removed


class RunFolder:
    """``with RunFolder(parent, run_id) as tmp:`` write into ``tmp``; on success it
    becomes ``parent/run_id``; on any error (Ctrl-C and SIGTERM included) it and the
    claim are removed and nothing is left behind."""

    def __init__(self, parent: Path, run_id: str):
        check_name(run_id, "command line", "--run-id")
        self.parent = Path(parent)
        self.final = self.parent / run_id
        self.tmp = self.parent / f"{TMP_PREFIX}{run_id}-{os.getpid()}"
        self.run_id = run_id

    def __enter__(self) -> Path:
        ensure_folder(self.parent)
        remove_stale_tmp(self.parent)
        try:
            self.final.mkdir()  # the claim: atomic, fails if another run has the name
        except FileExistsError:
            if not self._orphaned_claim():
                raise FileExistsError(f"{self.final} already exists; choose another --out "
                                      "or run id") from None
            # an empty claim whose maker died before writing anything: ours now
        try:
            self.tmp.mkdir()
            (self.tmp / CLAIM_FILE).write_text(json.dumps(
                {"run_id": self.run_id, "pid": os.getpid(), "host": socket.gethostname(),
                 "started": time.strftime("%Y-%m-%dT%H:%M:%S")}))
        except BaseException:
            self._discard()
            raise
        return self.tmp

    def _orphaned_claim(self) -> bool:
        """Is ``final`` an empty claim left by a run that died (killed between the claim
        and its first file), with no live maker? The makers' pids are in the names of
        their ``.tmp-<run-id>-<pid>`` folders."""
        try:
            if not self.final.is_dir() or any(self.final.iterdir()):
                return False
        except OSError:
            return False
        for tmp in self.parent.glob(f"{TMP_PREFIX}{self.run_id}-*"):
            pid = tmp.name.rsplit("-", 1)[-1]
            if pid.isdigit() and _alive(int(pid)):
                return False
            shutil.rmtree(tmp, ignore_errors=True)
        return True

    def _discard(self) -> None:
        shutil.rmtree(self.tmp, ignore_errors=True)
        try:
            self.final.rmdir()
        except OSError:
            pass

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self._discard()
            return
        (self.tmp / CLAIM_FILE).unlink()
        os.rename(self.tmp, self.final)  # replaces the empty claim


class FolderBusy(RuntimeError):
    """Another live process is writing the same output folder."""


class FolderLock:
    """An exclusive ``flock`` on ``<folder>/.lock`` held for a ``with`` block."""

    def __init__(self, folder: Path, what: str = "sweep"):
        self.folder = Path(folder)
        self.what = what
        self._fh = None

    def __enter__(self) -> FolderLock:
        ensure_folder(self.folder)
        fh = open(self.folder / ".lock", "a+")  # noqa: SIM115 (held until __exit__)
        try:
            fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as exc:
            fh.seek(0)
            holder = fh.read().strip() or "another process"
            fh.close()
            if exc.errno in (errno.EAGAIN, errno.EACCES):
                raise FolderBusy(f"{self.folder} is in use by another {self.what} "
                                 f"({holder}); wait for it or choose another --out") from None
            raise
        fh.seek(0)
        fh.truncate()
        fh.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
        fh.flush()
        self._fh = fh
        return self

    def __exit__(self, *exc) -> None:
        if self._fh is not None:
            self._fh.close()  # releases the lock
            self._fh = None


@functools.cache
def source_fingerprint() -> str:
    """SHA-256 of the package's Python source: the version string stays 0.1.0 across
    code changes, so reuse keyed on it would keep results of old code."""
    root = Path(__file__).resolve().parents[1]
    h = hashlib.sha256()
    for path in sorted(root.rglob("*.py")):
        h.update(str(path.relative_to(root)).encode() + b"\0" + path.read_bytes() + b"\0")
    return h.hexdigest()


def run_key(config: ScenarioConfig) -> str:
    """Fingerprint of everything a run's results depend on (not where it ran)."""
    resolved = to_toml_dict(config)
    folder = Path(resolved.pop("directory"))
    h = hashlib.sha256(tomli_w.dumps(resolved).encode())
    net = config.network
    for name in (net.nodes, net.edges, net.connections, net.net_file, *net.route_files):
        if name:
            h.update(name.encode() + b"\0" + (folder / name).read_bytes() + b"\0")
    h.update(source_fingerprint().encode())
    return h.hexdigest()


def reusable(folder: Path, key: str) -> bool:
    """Whether ``folder`` is a complete run made from the same inputs and code."""
    try:
        return (folder / "summary.json").is_file() and \
            (folder / RUN_KEY_FILE).read_text().strip() == key
    except OSError:
        return False


def move_aside(folder: Path, stale_root: Path) -> Path:
    """Move a folder that no longer matches into ``stale_root``, with a notice."""
    ensure_folder(stale_root, "stale/")
    target = stale_root / folder.name
    if target.exists():
        target = stale_root / f"{folder.name}-{time.strftime('%Y%m%d-%H%M%S')}-{os.getpid()}"
    os.rename(folder, target)
    print(f"dynaroute: {folder} no longer matches its config or the code; moved to {target}",
          file=sys.stderr)
    return target
