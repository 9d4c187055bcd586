import json
import os
import subprocess
import sys

import pytest

from locmap.study.cache import STAGE_RECORD, StageCache


def test_hit_after_miss_and_key_depends_on_inputs(tmp_path):
    cache = StageCache(tmp_path / "c")
    calls = []

    def compute(folder):
        calls.append(folder)
        (folder / "out.txt").write_text("hello")
        return {"n": 1}

    a = cache.run("map", {"res": 0.05, "loc": "gt"}, compute)
    b = cache.run("map", {"loc": "gt", "res": 0.05}, compute)  # same inputs, other order
    assert a == b and len(calls) == 1
    assert cache.hits["map"] == 1 and cache.misses["map"] == 1
    assert (a / "out.txt").read_text() == "hello"
    rec = cache.record(a)
    assert rec["inputs"] == {"loc": "gt", "res": 0.05} and rec["result"] == {"n": 1}
    c = cache.run("map", {"res": 0.1, "loc": "gt"}, compute)
    assert c != a and len(calls) == 2
    assert cache.key("map", {"x": 1}) != cache.key("strips", {"x": 1})


def test_crash_mid_stage_leaves_nothing_trusted(tmp_path):
    cache = StageCache(tmp_path)

    def crash(folder):
        (folder / "half.txt").write_text("partial")
        raise RuntimeError("killed")

    with pytest.raises(RuntimeError):
        cache.run("s", {"a": 1}, crash)
    assert not cache.is_done("s", {"a": 1})
    assert not any(p.name.startswith(".") for p in (tmp_path / "s").iterdir())
    # a folder without a record (e.g. a kill -9 after a manual copy) is recomputed
    final = cache.folder("s", {"a": 1})
    final.mkdir(parents=True)
    (final / "junk").write_text("x")
    out = cache.run("s", {"a": 1}, lambda f: (f / "ok").write_text("1"))
    assert (out / "ok").exists() and not (out / "junk").exists()
    assert json.loads((out / STAGE_RECORD).read_text())["stage"] == "s"


def test_clean_partial(tmp_path):
    cache = StageCache(tmp_path)
    (tmp_path / "s").mkdir()
    done = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"],
                          capture_output=True, text=True, check=True)  # fmt: skip
    dead = tmp_path / "s" / f".abc.tmp-{int(done.stdout)}"  # a process that has ended
    own = tmp_path / "s" / f".def.tmp-{os.getpid()}"  # this process: a crashed earlier run
    dead.mkdir()
    own.mkdir()
    # another study's stage in progress on the same cache (a live process) is kept
    with subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"]) as other:
        try:
            live = tmp_path / "s" / f".ghi.tmp-{other.pid}"
            live.mkdir()
            assert cache.clean_partial() == 2
            assert not dead.exists() and not own.exists() and live.is_dir()
        finally:
            other.kill()
    other.wait()
    assert cache.clean_partial() == 1 and not live.exists()
