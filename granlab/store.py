"""The result store: a folder of run datasets keyed by what decides their numbers.

::

    results/
      3f9c0e2a51b7d4e86a0c1f2b.nc     the run dataset (granlab.dataset), one per run
      3f9c0e2a51b7d4e86a0c1f2b.json   its record: key, status, configuration, timings
      .locks/3f9c0e2a51b7d4e86a0c1f2b.lock

**Key.**  :meth:`Store.key` is the SHA-256 (first 24 hex digits) of the run's fully
resolved configuration with files named by content (:meth:`granlab.scene.Scene.content_config`:
a mesh moved to another folder is the same run, an edited one is not) together with the
versions that change its numbers: granlab's and those of the packages that provide its
container, schedule and solver.  A result stored under another key is never reused.

**Index: one JSON record per run, not one shared index file.**  Each record has exactly
one writer at a time, the process holding that run's lock, and is replaced atomically
(temporary name, ``os.replace``), so there is no read-modify-write of a shared file to
serialise, concurrent studies on one store never lose each other's entries, and a killed
process leaves every other record intact.  :meth:`Store.records` reads them all (the
index); a store of thousands of runs reads in well under a second.

**Writes.**  A run takes its lock (``fcntl.flock`` on ``.locks/KEY.lock``; the kernel
releases it when the process dies, so a SIGKILL leaves no stale lock), removes the
temporary files a killed predecessor left, records ``status = "running"``, runs, writes
the dataset to a temporary name and renames it into place, and only then records
``status = "complete"`` together with the dataset's size and SHA-256 (``file_size``,
``file_sha256``), the steps it ran (``n_steps``: fewer than the scene's when it stopped
once periodic, ``rotation.until``) and why it ended (``until``).  A record still saying ``running`` whose lock nobody holds is reported
as ``interrupted``.  Nothing is created until the first run is written.

**A damaged dataset is never trusted.**  :meth:`Store.is_complete` is true only for a run
whose record says ``complete`` and whose dataset exists, has the recorded size and starts
with a netCDF signature (and, for a store opened with ``verify=True``, has the recorded
SHA-256).  A
run that fails one of these reads ``broken`` (with ``error`` saying why) in
:meth:`Store.record` and :meth:`Store.records`; a study reruns it and a report lists it
as broken.  The size and the signature are cheap (a stat and 8 bytes); the checksum reads
the whole file, hence ``verify``.
"""

from __future__ import annotations

import contextlib
import datetime
import errno
import fcntl
import hashlib
import json
import os
import platform
import tempfile
import time
import warnings
from pathlib import Path

from . import __version__
from .dataset import _umask
from .scene import Scene, canonical_json

#: hex digits of the SHA-256 kept as the key (96 bits)
KEY_LENGTH = 24

#: statuses a record can hold
STATUSES = ("running", "complete", "failed", "interrupted", "broken")

#: the first bytes of a netCDF-4 (HDF5) file, as granlab writes them; classic netCDF starts with b"CDF"
HDF5_SIGNATURE = b"\x89HDF\r\n\x1a\n"

#: bytes read at a time for a checksum
_CHUNK = 1 << 20


class StoreError(RuntimeError):
    """The store cannot be used (not a folder, not writable) or holds no such run."""


def code_versions(scene: Scene) -> dict[str, str]:
    """The versions that change a run's numbers: granlab's and its container, schedule and solver providers'."""
    from .simulation import plugin_provenance

    return {"granlab": __version__, **plugin_provenance(scene)}


def file_digest(path) -> tuple[int, str]:
    """(size in bytes, SHA-256 hex digest) of the file at ``path``."""
    digest, size = hashlib.sha256(), 0
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(_CHUNK), b""):
            digest.update(chunk)
            size += len(chunk)
    return size, digest.hexdigest()


def _now() -> str:
    return datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="milliseconds")


class Store:
    """A result store at ``path`` (a folder; created when the first run is written).

    ``verify``: check every complete run's dataset against its recorded SHA-256 (reads
    each file once per change), not only its size and netCDF signature.
    """

    def __init__(self, path, verify: bool = False):
        self.path = Path(path).expanduser().absolute()
        self.verify = verify
        self._checked: dict[tuple, str | None] = {}

    def __repr__(self):
        return f"Store({str(self.path)!r})"

    # -- keys and paths --------------------------------------------------------------

    def key(self, scene: Scene) -> str:
        """The run's key: a hash of its content configuration and the versions that change its numbers."""
        payload = {"config": scene.content_config(), "versions": code_versions(scene)}
        return hashlib.sha256(canonical_json(payload).encode()).hexdigest()[:KEY_LENGTH]

    def path_for(self, key: str) -> Path:
        """The run dataset of ``key`` (it exists once the run is complete)."""
        return self.path / f"{key}.nc"

    def record_path(self, key: str) -> Path:
        return self.path / f"{key}.json"

    def _lock_path(self, key: str) -> Path:
        return self.path / ".locks" / f"{key}.lock"

    # -- reading ---------------------------------------------------------------------

    def _read_record(self, path: Path) -> dict | None:
        try:
            return json.loads(path.read_text(encoding="utf-8"))
        except FileNotFoundError:
            return None
        except (OSError, ValueError) as e:
            raise StoreError(f"{path}: unreadable record: {e}") from None

    def record(self, key: str) -> dict | None:
        """The record of ``key``, or None when there is none; a damaged dataset's reads ``broken``."""
        record = self._read_record(self.record_path(key))
        return None if record is None else self._checked_record(key, record)

    def _checked_record(self, key: str, record: dict) -> dict:
        if record.get("status") != "complete":
            return record
        why = self.damage(key, record)
        return record if why is None else {**record, "status": "broken", "error": why}

    def damage(self, key: str, record: dict | None = None, verify: bool | None = None) -> str | None:
        """Why the dataset of the complete run ``key`` cannot be trusted, or None when it can.

        Missing, another size than recorded, not starting with a netCDF signature, or
        (``verify``, default the store's) another SHA-256 than recorded.  These checks
        read a few bytes a run (a store of thousands lists in about a second); damage in
        the middle of a file of the right size is found by ``verify``, or when the
        dataset is opened.  Records written before sizes were recorded are checked for
        existence and the signature only.
        """
        record = self._read_record(self.record_path(key)) if record is None else record
        verify = self.verify if verify is None else verify
        path = self.path_for(key)
        try:
            stat = path.stat()
        except FileNotFoundError:
            return f"dataset {path.name} is missing"
        except OSError as e:
            return f"dataset {path.name} cannot be read: {e}"
        size = (record or {}).get("file_size")
        if size is not None and stat.st_size != size:
            return f"dataset {path.name} is {stat.st_size} bytes, its record says {size} (truncated or replaced)"
        memo = (key, stat.st_size, stat.st_mtime_ns, verify and (record or {}).get("file_sha256"))
        if memo not in self._checked:
            self._checked[memo] = self._content_damage(path, record or {}, verify)
        return self._checked[memo]

    @staticmethod
    def _content_damage(path: Path, record: dict, verify: bool) -> str | None:
        try:
            with open(path, "rb") as f:
                head = f.read(len(HDF5_SIGNATURE))
        except OSError as e:
            return f"dataset {path.name} cannot be read: {e}"
        if head != HDF5_SIGNATURE and head[:3] != b"CDF":
            return f"dataset {path.name} is not readable as netCDF (it does not start with a netCDF signature)"
        if verify and record.get("file_sha256"):
            _, digest = file_digest(path)
            if digest != record["file_sha256"]:
                return f"dataset {path.name} does not match its recorded SHA-256 (changed since it was written)"
        return None

    def is_complete(self, key: str) -> bool:
        """Whether ``key`` is stored complete: its record says so and its dataset is whole (:meth:`damage`)."""
        record = self.record(key)
        return bool(record) and record.get("status") == "complete"

    def open(self, key: str):
        """The run dataset of a complete run (``xarray.open_dataset``, lazy; close it when done)."""
        import xarray as xr

        record = self.record(key)
        if not record or record.get("status") != "complete":
            status = record.get("status") if record else "not in the store"
            if record and record.get("status") == "broken":
                status += f": {record['error']}"
            raise StoreError(f"{self.path}: run {key} is not complete ({status})")
        try:
            return xr.open_dataset(self.path_for(key), engine="netcdf4")
        except (OSError, ValueError) as e:
            raise StoreError(f"{self.path}: run {key} is broken: cannot open {self.path_for(key).name}: {e}") from None

    def records(self) -> list[dict]:
        """Every run's record (the index), sorted by key; a dead run's ``running`` reads ``interrupted``."""
        if not self.path.is_dir():
            return []
        out = []
        for path in sorted(self.path.glob("*.json")):
            record = self._read_record(path)
            if record is None:  # pragma: no cover - removed while listing
                continue
            if record.get("status") == "running" and not self._held(record.get("key", path.stem)):
                record["status"] = "interrupted"
            out.append(self._checked_record(record.get("key", path.stem), record))
        return out

    def _held(self, key: str) -> bool:
        """Whether some process holds the lock of ``key``."""
        try:
            fd = os.open(self._lock_path(key), os.O_RDWR)
        except FileNotFoundError:
            return False
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as e:
            if e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                return True
            raise
        finally:
            os.close(fd)  # closing drops the lock if we got it
        return False

    def find(self, prefix: str) -> str:
        """The key that starts with ``prefix`` (at least 4 hex digits); StoreError when none or several do."""
        prefix = prefix.strip().lower()
        if len(prefix) < 4 or any(c not in "0123456789abcdef" for c in prefix):
            raise StoreError(f"{self.path}: {prefix!r} is not a run key (the hex digits of a key, 4 or more)")
        keys = sorted(p.stem for p in self.path.glob(f"{prefix}*.json")) if self.path.is_dir() else []
        if not keys:
            raise StoreError(f"{self.path}: no run with a key starting {prefix}")
        if len(keys) > 1:
            raise StoreError(f"{self.path}: {len(keys)} runs have keys starting {prefix} ({', '.join(keys)}); "
                             "give more digits")
        return keys[0]

    # -- writing ---------------------------------------------------------------------

    def remove(self, key: str) -> bool:
        """Remove the run ``key`` (dataset, record, lock); False, removing nothing, when another process holds it."""
        with self.lock(key, wait=False) as held:
            if not held:
                return False
            self._remove_leftovers(key)
            for path in (self.path_for(key), self.record_path(key)):
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
        with contextlib.suppress(FileNotFoundError):
            self._lock_path(key).unlink()
        return True

    def _ensure(self) -> None:
        if self.path.exists() and not self.path.is_dir():
            raise StoreError(f"{self.path}: the store must be a folder; this is a file")
        try:
            (self.path / ".locks").mkdir(parents=True, exist_ok=True)
        except OSError as e:
            raise StoreError(f"{self.path}: cannot create the store: {e}") from None

    @contextlib.contextmanager
    def lock(self, key: str, wait: bool = True):
        """Hold the lock of ``key`` for the block; yields False (without waiting) when another process has it."""
        self._ensure()
        fd = os.open(self._lock_path(key), os.O_RDWR | os.O_CREAT, 0o666)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | (0 if wait else fcntl.LOCK_NB))
            except OSError as e:
                if not wait and e.errno in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                    yield False
                    return
                raise
            yield True
        finally:
            os.close(fd)

    def write_record(self, key: str, record: dict) -> None:
        """Replace the record of ``key`` atomically (call it holding the key's lock)."""
        self._ensure()
        target = self.record_path(key)
        fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=self.path)
        try:
            with os.fdopen(fd, "w", encoding="utf-8") as f:
                json.dump(record, f, indent=1, sort_keys=True, allow_nan=False, default=str)
                f.flush()
                os.fsync(f.fileno())
            os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 would hide the record from others
            os.replace(tmp, target)
        except BaseException:
            with contextlib.suppress(FileNotFoundError):
                os.unlink(tmp)
            raise

    def _remove_leftovers(self, key: str) -> list[str]:
        """Temporary files of ``key`` a killed writer left (call it holding the key's lock)."""
        removed = []
        for pattern in (f".{key}.nc.*.tmp", f".{key}.json.*.tmp"):
            for path in self.path.glob(pattern):
                with contextlib.suppress(FileNotFoundError):
                    path.unlink()
                    removed.append(path.name)
        return removed

    def run(self, scene: Scene, key: str | None = None, study: str = "", force: bool = False,
            progress: bool = False, wait: bool = True) -> dict:
        """Run ``scene`` into the store unless it is complete there (``force``: anyway); returns its record.

        The record's ``status`` is ``complete``, ``failed`` (with ``error``), ``skipped``
        (complete already, or completed by another process while this one waited), or
        ``busy`` (another process holds the run and ``wait`` is false; nothing done).
        """
        from .dataset import write_dataset
        from .simulation import SolverWarningSummary, run_scene

        key = key or self.key(scene)
        with self.lock(key, wait=wait) as held:
            if not held:
                return {"key": key, "name": scene.name, "status": "busy"}
            self._remove_leftovers(key)
            if not force and self.is_complete(key):
                return {**self.record(key), "status": "skipped"}
            record = {
                "key": key,
                "status": "running",
                "name": scene.name,
                "study": study,
                "swept": scene.swept,
                "source": str(Path(scene.source).resolve()) if Path(scene.source).is_file() else str(scene.source),
                "config": scene.config,
                "versions": code_versions(scene),
                "file": self.path_for(key).name,
                "host": platform.node(),
                "pid": os.getpid(),
                "n_steps": scene.n_steps,
                "started": _now(),
            }
            self.write_record(key, record)
            start = time.perf_counter()
            try:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", SolverWarningSummary)  # counted in the record instead
                    ds = run_scene(scene, progress=progress)
                ds.attrs.update(store_key=key, study=study, swept=canonical_json(scene.swept))
                write_dataset(ds, self.path_for(key))
                size, digest = file_digest(self.path_for(key))
            except KeyboardInterrupt:
                self.write_record(key, {**record, "status": "interrupted", "finished": _now()})
                raise
            except Exception as e:  # noqa: BLE001 - the run failed; the record says why and the study goes on
                self.write_record(key, {**record, "status": "failed", "finished": _now(),
                                        "wall_seconds": time.perf_counter() - start,
                                        "error": f"{type(e).__name__}: {e}"})
                return {**record, "status": "failed", "error": f"{type(e).__name__}: {e}"}
            record.update(
                status="complete",  # last: the mark that the dataset above is whole
                finished=_now(),
                file_size=size,
                file_sha256=digest,
                wall_seconds=time.perf_counter() - start,
                setup_seconds=float(ds.attrs["setup_seconds"]),
                loop_seconds=float(ds.attrs["loop_seconds"]),
                solver_warning_steps=int(ds.attrs["solver_warning_steps"]),
                unconverged_steps=int((~ds.solver_converged.values).sum()),
                solver_iterations=int(ds.solver_iterations.values.sum()),
                n_steps=int(ds.attrs["n_steps"]),  # the steps it ran: fewer when it stopped once periodic
                until=str(ds.attrs.get("until", "")),
            )
            self.write_record(key, record)
            return record


__all__ = ["Store", "StoreError", "KEY_LENGTH", "STATUSES", "code_versions", "file_digest"]
