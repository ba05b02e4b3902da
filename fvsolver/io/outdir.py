"""Output folders that fvsolver owns: checked before a solve, replaced whole, never half-written.

A run writes into a folder that is new, empty, or marked as fvsolver's by its manifest
(``manifest.json``: the files the last run wrote, relative to the folder, and the hash of its
fully resolved case).  Writing goes

    files written into a staging folder ``.fvsolver-staging-<pid>`` inside the target
      -> each renamed into place (same file system: atomic)
      -> files of the previous manifest that this run did not write are removed
      -> the new manifest is written (through a temporary name and a rename) last,

so a killed run leaves either the previous complete set or files whose manifest does not list
them, never a file that looks complete and is not; a staging folder left by a killed run is
removed by the next (one of a live process is left alone).  A non-empty folder without a
manifest is someone else's: it is refused unless ``force`` (then fvsolver writes its files
beside the others and removes none of them).

A folder is writable when a probe file can be created in it and removed (not by
``os.access``, which a read-only or pseudo file system answers wrongly).  One writer at a
time: :meth:`OutputFolder.locked` holds the folder's lock (a file named by the folder's
absolute path in the machine's temporary folder, holding the writer's pid) from before the
work until its files are in place; a second writer is refused at once naming the holder, a
lock whose process is gone is taken over.
"""

from __future__ import annotations

import contextlib
import hashlib
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable, Iterable

from ..errors import CaseError

MANIFEST = "manifest.json"
STAGING_PREFIX = ".fvsolver-staging-"


def _alive(pid: int) -> bool:
    """Whether process ``pid`` exists (on this machine)."""
    if pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process: it exists
        return True
    return True


def _pid_of(name: str, prefix: str) -> int:
    tail = name[len(prefix):]
    return int(tail) if tail.isdigit() else -1


def _ours(name: str) -> bool:
    """Entries fvsolver puts in a folder beside the files it lists (staging folders)."""
    return name.startswith(STAGING_PREFIX)


def case_hash(case_dict: dict) -> str:
    """sha256 of the resolved case's physics (:func:`fvsolver.case.physics_dict`: without
    the settings of how it runs, backend and workers) as canonical JSON (sorted keys)."""
    from ..case import physics_dict

    text = json.dumps(physics_dict(case_dict), sort_keys=True, separators=(",", ":"),
                      default=str)
    return hashlib.sha256(text.encode()).hexdigest()


def _probe_write(key: str, target: Path, folder: Path) -> None:
    """CaseError unless a file can be created in ``folder`` (``target`` or its first
    existing ancestor) and removed."""
    try:
        fd, name = tempfile.mkstemp(prefix=".fvsolver-probe-", dir=folder)
        os.close(fd)
        os.unlink(name)
    except OSError as err:
        raise CaseError(key, f"{target}: cannot write in {folder} "
                        f"({err.strerror or err})") from None


def read_manifest(folder: Path) -> dict | None:
    try:
        data = json.loads((Path(folder) / MANIFEST).read_text())
    except (OSError, ValueError):
        return None
    return data if isinstance(data, dict) and isinstance(data.get("files"), list) else None


class OutputFolder:
    """The output folder of one run (or study), checked on construction: nothing is created
    until :meth:`publish`.  ``key`` names the option in error messages."""

    def __init__(self, path: str | Path, *, force: bool = False, key: str = "--out"):
        self.path = Path(path)
        self.key = key
        self.force = force
        self._check()

    def _check(self) -> None:
        p = self.path
        if p.exists() and not p.is_dir():
            raise CaseError(self.key, f"{p} exists and is not a folder")
        probe = p
        while not probe.exists():  # the first existing ancestor must be a writable folder
            if probe.parent == probe:
                break
            probe = probe.parent
        if not probe.is_dir():
            raise CaseError(self.key, f"{p}: {probe} is a file, not a folder")
        _probe_write(self.key, p, probe)
        if p.is_dir() and not self.force and read_manifest(p) is None:
            foreign = [e.name for e in p.iterdir() if not _ours(e.name)]
            if foreign:
                raise CaseError(self.key, f"{p} holds files fvsolver did not write (e.g. "
                                f"{sorted(foreign)[0]!r}); choose another folder, empty it, "
                                "or pass --force to write beside them")

    @property
    def lock_path(self) -> Path:
        """The lock of this folder: a file named by its absolute path in the machine's
        temporary folder (nothing is put in or beside the folder before its files)."""
        digest = hashlib.sha256(str(self.path.resolve()).encode()).hexdigest()[:20]
        return Path(tempfile.gettempdir()) / "fvsolver-locks" / f"{digest}.lock"

    @contextlib.contextmanager
    def locked(self):
        """Hold the folder's lock for the work inside (module docstring): refused
        (CaseError naming the holder's pid) while another live process holds it."""
        self._check()
        lock = self.lock_path
        lock.parent.mkdir(parents=True, exist_ok=True)
        while True:
            try:
                fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
                break
            except FileExistsError:
                try:
                    holder = int(lock.read_text().split()[0])
                except (OSError, ValueError, IndexError):
                    holder = -1
                if holder != os.getpid() and _alive(holder):
                    raise CaseError(self.key, f"{self.path} is being written by another "
                                    f"fvsolver process (pid {holder}); wait for it or choose "
                                    "another folder") from None
                lock.unlink(missing_ok=True)  # its process is gone: take it over
        with os.fdopen(fd, "w") as fh:
            fh.write(f"{os.getpid()} {self.path.resolve()}\n")
        try:
            yield self
        finally:
            lock.unlink(missing_ok=True)

    def claim(self) -> None:
        """Create the folder and mark it as fvsolver's before a long study writes into it
        point by point (a manifest listing nothing new yet), so that a rerun after a kill
        finds its own folder."""
        self._check()
        self.path.mkdir(parents=True, exist_ok=True)
        if read_manifest(self.path) is None:
            self._write_manifest({"written_by": "fvsolver", "case_hash": None, "files": []})

    def write_file(self, rel: str, write: Callable[[Path], object]) -> Path:
        """Write one file in place atomically: ``write(tmp)`` writes a temporary name beside
        the target, which is then renamed to it."""
        target = self.path / rel
        target.parent.mkdir(parents=True, exist_ok=True)
        tmp = target.with_name(f".{target.name}.tmp-{os.getpid()}")
        try:
            write(tmp)
            os.replace(tmp, target)
        finally:
            tmp.unlink(missing_ok=True)
        return target

    def _write_manifest(self, manifest: dict) -> None:
        self.write_file(MANIFEST, lambda tmp: tmp.write_text(json.dumps(manifest, indent=2)
                                                              + "\n"))

    def publish(self, case_dict: dict, write: Callable[[Path], Iterable[Path]],
                keep: Iterable[str] = ()) -> list[Path]:
        """Run ``write(staging)`` (it writes its files under the staging folder and returns
        their paths), then put them in place as the module docstring says; ``keep``: files
        already in place (written with :meth:`write_file`) that belong to this run too.
        Returns the final paths (the manifest last)."""
        self._check()
        self.path.mkdir(parents=True, exist_ok=True)
        for old in self.path.glob(STAGING_PREFIX + "*"):  # a killed run's, not a live one's
            pid = _pid_of(old.name, STAGING_PREFIX)
            if pid != os.getpid() and not _alive(pid):
                shutil.rmtree(old, ignore_errors=True)
        staging = self.path / f"{STAGING_PREFIX}{os.getpid()}"
        staging.mkdir()
        try:
            rel = [Path(f).relative_to(staging) for f in write(staging)]
            previous = read_manifest(self.path)
            for r in rel:
                target = self.path / r
                target.parent.mkdir(parents=True, exist_ok=True)
                os.replace(staging / r, target)
            files = [r.as_posix() for r in rel] + [k for k in keep
                                                   if k not in {r.as_posix() for r in rel}]
            if previous is not None:
                for name in previous["files"]:
                    if name not in files:
                        self._remove(name)
            self._write_manifest({"written_by": "fvsolver", "case_hash": case_hash(case_dict),
                                  "files": files})
        finally:
            shutil.rmtree(staging, ignore_errors=True)
        return [self.path / r for r in files] + [self.path / MANIFEST]

    def _remove(self, name: str) -> None:
        """Remove a file of the previous manifest (only inside the folder), and the folders
        it leaves empty."""
        target = (self.path / name).resolve()
        root = self.path.resolve()
        if root not in target.parents or not target.is_file():
            return
        target.unlink()
        parent = target.parent
        while parent != root and not any(parent.iterdir()):
            parent.rmdir()
            parent = parent.parent
