"""A content-addressed cache of pipeline stages, so that a re-run recomputes only what changed.

A stage's output is a folder ``<root>/<stage>/<key>/`` where the key is the hash of the
stage's inputs (its configuration and the keys of the stages it consumes). The folder is
computed under a temporary name and renamed into place only when complete, with a
``_stage.json`` record inside; a crash mid-stage leaves a temporary folder that is never
trusted and is cleaned up by the next run. Every output therefore carries the resolved
inputs that produced it.
"""

from __future__ import annotations

import json
import os
import shutil
import time
from collections import Counter
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from locmap.config import config_hash, config_to_json

__all__ = ["STAGE_RECORD", "StageCache"]

#: File written last inside a finished stage folder.
STAGE_RECORD = "_stage.json"


class StageCache:
    """Stage outputs under ``root``, keyed by the hash of their inputs.

    Parameters
    ----------
    root : str or os.PathLike
        Folder of the cache (created when missing).

    Attributes
    ----------
    hits, misses : collections.Counter
        Per stage name, how many lookups found a finished folder or computed one.
    seconds : collections.Counter
        Per stage name, the wall time spent computing (not in the records: a stage's
        record depends only on its inputs).
    """

    def __init__(self, root: str | os.PathLike) -> None:
        self.root = Path(root)
        self.root.mkdir(parents=True, exist_ok=True)
        self.hits: Counter[str] = Counter()
        self.misses: Counter[str] = Counter()
        self.seconds: Counter[str] = Counter()

    @staticmethod
    def key(stage: str, inputs: Mapping[str, Any]) -> str:
        """The cache key of ``stage`` run on ``inputs`` (a JSON-able mapping or dataclass)."""
        return config_hash({"stage": stage, "inputs": inputs})[:20]

    def folder(self, stage: str, inputs: Mapping[str, Any]) -> Path:
        """Where the output of ``stage`` on ``inputs`` lives (whether or not it exists yet)."""
        return self.root / stage / self.key(stage, inputs)

    def is_done(self, stage: str, inputs: Mapping[str, Any]) -> bool:
        """Whether ``stage`` on ``inputs`` finished (its record is written last)."""
        return (self.folder(stage, inputs) / STAGE_RECORD).is_file()

    def run(
        self,
        stage: str,
        inputs: Mapping[str, Any],
        compute: Callable[[Path], Any],
    ) -> Path:
        """Return the finished folder of ``stage`` on ``inputs``, computing it if needed.

        Parameters
        ----------
        stage : str
            Stage name (a folder name).
        inputs : mapping
            Everything the output depends on; JSON-serialisable.
        compute : callable
            ``compute(folder)`` writes the stage's files into ``folder`` (a fresh, empty
            temporary folder); its return value, if JSON-serialisable, is stored in the
            record as ``"result"``.

        Returns
        -------
        pathlib.Path
            The finished folder.
        """
        final = self.folder(stage, inputs)
        if (final / STAGE_RECORD).is_file():
            self.hits[stage] += 1
            return final
        self.misses[stage] += 1
        final.parent.mkdir(parents=True, exist_ok=True)
        tmp = final.with_name(f".{final.name}.tmp-{os.getpid()}")
        if tmp.exists():
            shutil.rmtree(tmp)
        tmp.mkdir()
        t0 = time.perf_counter()
        try:
            result = compute(tmp)
            self.seconds[stage] += time.perf_counter() - t0
            record = {
                "stage": stage,
                "key": final.name,
                "inputs": json.loads(config_to_json(inputs)),
            }
            try:
                json.dumps(result)
                record["result"] = result
            except TypeError:
                pass
            (tmp / STAGE_RECORD).write_text(json.dumps(record, indent=2, sort_keys=True))
            if final.exists():  # a folder without its record: an interrupted older layout
                shutil.rmtree(final)
            os.replace(tmp, final)
        except BaseException:
            shutil.rmtree(tmp, ignore_errors=True)
            raise
        return final

    def record(self, folder: str | os.PathLike) -> dict:
        """The ``_stage.json`` record of a finished folder."""
        return json.loads((Path(folder) / STAGE_RECORD).read_text())

    def clean_partial(self) -> int:
        """Remove temporary folders left by interrupted runs; returns how many.

        A folder whose process (the pid in its name) still runs on this machine is another
        study's stage in progress on the same cache, and is kept.
        """
        n = 0
        for tmp in self.root.glob("*/.*.tmp-*"):
            if _process_alive(tmp.name.rsplit("-", 1)[-1]):
                continue
            shutil.rmtree(tmp, ignore_errors=True)
            n += 1
        return n


def _process_alive(pid_text: str) -> bool:
    """Whether ``pid_text`` names a running process of this machine (not this one's own)."""
    try:
        pid = int(pid_text)
    except ValueError:
        return False
    if pid <= 0 or pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # it exists, under another user
        return True
    except OSError:
        return False
    return True
