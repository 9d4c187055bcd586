"""Output cases of the study commands (see cases.py): ``study`` and ``demo``.

A study's output is its own folder ``<results>/<name>/`` (the results folder around it is
a container the study writes nothing else into, apart from the stage cache), so ``out`` is
given as ``--results <parent> --set name=<folder name>``; the cache folder is a case of its
own. The folders are checked before the configuration is resolved and before any
simulation, so every bad-path case is refused in well under a second (the tiny config
below is never run). A study folder of an earlier run continues in place (resumable by
design); the ``existing`` case is a folder of other files, refused without ``--force``.
"""

from __future__ import annotations

from pathlib import Path

from .cases import Case, Setup

# the smallest study of tests/locmap/test_study.py: tiny-v0's truth map, one baseline
_TINY = (
    'name = "cli"\nworlds = ["tiny-v0"]\ntrue_map = true\nlocalizers = []\n'
    'baselines = ["mean-height"]\nworkers = 1\n'
    '[[models]]\nmodel = "compact"\ntasks = ["classification"]\ntrain = { epochs = 1 }\n'
)


def _config(tmp: Path) -> Path:
    path = tmp / "tiny.toml"
    path.write_text(_TINY)
    return path


def _study(command: str):
    def build(tmp: Path) -> Setup:
        cfg = _config(tmp)

        def argv(out: str) -> list[str]:
            where = ["--results", str(Path(out).parent), "--set", f"name={Path(out).name}"]
            return [command, "--config", str(cfg), *where]

        return Setup(argv=argv, inputs=[cfg])

    return build


def _study_cache(tmp: Path) -> Setup:
    cfg = _config(tmp)
    results = tmp / "results"
    return Setup(
        argv=lambda out: ["study", "--config", str(cfg), "--results", str(results), "--cache", out],
        inputs=[cfg],
    )


CASES = [
    Case("study", "dir", _study("study"), option="--results"),
    Case("demo", "dir", _study("demo"), option="--results"),
    Case("study-cache", "dir", _study_cache, option="--cache"),
]
