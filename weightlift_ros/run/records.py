"""A learning run's output folder (docs/output.md): ``run_NNN/config.json``, one JSON line per
finished trial in ``trials.jsonl``, ``summary.json`` at the end, and - from the ROS learner - one
rosbag2 folder per trial under ``bags/`` and, when the imitation trial ran over the graph,
``imitation.json`` and its bag ``bags/imitation``.

A trial's line is appended and flushed to disk only when the trial is finished, so a crash loses at
most the trial in flight; a torn last line (a crash mid-write) is dropped on reading.
"""

from __future__ import annotations

import errno
import json
import os
import shutil
import tempfile
from pathlib import Path
from typing import Any

from weightlift_ros.search.trial_record import TrialRecord

IMITATION_FILE = "imitation.json"

# Why an output cannot be written, in the user's words; any other errno is named by its strerror.
_OUTPUT_CAUSES = {errno.ENOSPC: "disk full", errno.EDQUOT: "disk quota exceeded",
                  errno.EROFS: "read-only file system", errno.EACCES: "permission denied",
                  errno.EPERM: "permission denied", errno.ENOTDIR: "a path component is a file"}


def is_output_error(e: OSError) -> bool:
    """Whether ``e`` says an output cannot be written (full, read-only, no permission)."""
    return e.errno in _OUTPUT_CAUSES


def output_error(e: OSError) -> str:
    """One line for an OSError met while writing a run's output: the cause, the file, what to do
    (docs/faults.md). Disk full and unwritable folders end a run this way, never as a traceback."""
    cause = _OUTPUT_CAUSES.get(e.errno or 0, e.strerror or type(e).__name__)
    where = f" ({e.filename})" if e.filename else ""
    return (f"cannot write the output: {cause}{where}; finished trials are kept - free space or "
            f"choose another output folder, then run the same command again to resume")


def check_writable(folder: str | os.PathLike[str], make: bool = True) -> None:
    """Create ``folder`` if needed and write a probe file in it; raises OSError if either fails,
    so an unwritable output is refused before anything starts. With ``make=False`` nothing is
    left behind: the probe goes into the nearest folder that exists on the way to ``folder``
    (for a refusal that must come before anything is made, and before slower checks)."""
    path = Path(folder)
    if not make:
        while not path.exists() and path.parent != path:
            path = path.parent
        if not path.is_dir():
            raise NotADirectoryError(errno.ENOTDIR, os.strerror(errno.ENOTDIR), str(path))
    else:
        path.mkdir(parents=True, exist_ok=True)
    with tempfile.NamedTemporaryFile(dir=path, prefix=".write_probe_"):
        pass


class RunFolder:
    def __init__(self, root: str | os.PathLike[str], run: int) -> None:
        self.run = run
        self.root = Path(root)
        self.path = self.root / f"run_{run:03d}"

    @property
    def trials_file(self) -> Path:
        return self.path / "trials.jsonl"

    @property
    def config_file(self) -> Path:
        return self.path / "config.json"

    def bag_path(self, trial: int) -> Path:
        return self.path / "bags" / f"trial_{trial:05d}"

    @property
    def imitation_bag_path(self) -> Path:
        return self.path / "bags" / "imitation"

    @property
    def imitation_file(self) -> Path:
        return self.path / IMITATION_FILE

    def remove_imitation(self) -> None:
        """Drop an imitation trial's record and bag (a run that will not use them)."""
        self.imitation_file.unlink(missing_ok=True)
        shutil.rmtree(self.imitation_bag_path, ignore_errors=True)

    def saved_config(self) -> dict[str, Any] | None:
        """The configuration of the run in this folder, if there is one."""
        if not self.config_file.exists():
            return None
        config: dict[str, Any] = json.loads(self.config_file.read_text(encoding="utf-8"))
        return config

    def create(self, config: dict[str, Any]) -> None:
        """Make the folder, or check that an existing one was made with the same configuration."""
        self.path.mkdir(parents=True, exist_ok=True)
        cfg = self.config_file
        old = self.saved_config()
        if old is not None:
            if old != json.loads(json.dumps(config)):
                raise ValueError(f"{self.path}: holds a run with another configuration; "
                                 f"choose another output folder to start afresh")
            return
        tmp = cfg.with_suffix(".tmp")
        tmp.write_text(json.dumps(config, indent=2, sort_keys=True), encoding="utf-8")
        os.replace(tmp, cfg)

    def records(self) -> list[TrialRecord]:
        if not self.trials_file.exists():
            return []
        out = []
        with open(self.trials_file, encoding="utf-8") as f:
            for line in f:
                try:
                    d = json.loads(line)
                except json.JSONDecodeError:
                    break           # a torn last line from a crash
                out.append(TrialRecord.from_json(d))
        return out

    def truncate_to(self, records: list[TrialRecord]) -> None:
        """Rewrite the file with exactly these records (drops a torn tail before appending)."""
        tmp = self.trials_file.with_suffix(".tmp")
        with open(tmp, "w", encoding="utf-8") as f:
            for r in records:
                f.write(json.dumps(r.to_json()) + "\n")
        os.replace(tmp, self.trials_file)

    def append(self, record: TrialRecord) -> None:
        with open(self.trials_file, "a", encoding="utf-8") as f:
            f.write(json.dumps(record.to_json()) + "\n")
            f.flush()
            os.fsync(f.fileno())

    def write_summary(self, summary: dict[str, Any]) -> None:
        self._write_json("summary.json", summary)

    def write_imitation(self, info: dict[str, Any]) -> None:
        self._write_json(IMITATION_FILE, info)

    def _write_json(self, name: str, doc: dict[str, Any]) -> None:
        self.path.mkdir(parents=True, exist_ok=True)
        tmp = self.path / (name + ".tmp")
        tmp.write_text(json.dumps(doc, indent=2, sort_keys=True), encoding="utf-8")
        os.replace(tmp, self.path / name)
