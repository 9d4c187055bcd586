"""The study: the top layer, with :mod:`locmap.cli` the only package that knows every other.

A study sweeps worlds x localizers x seeds -> maps -> strips -> models and baselines, every
stage cached (:mod:`locmap.study.cache`); :mod:`~locmap.study.config` says what a study is,
:mod:`~locmap.study.stages` the cached stages, :mod:`~locmap.study.run` runs them and
:mod:`~locmap.study.report` writes the table, summary and plots.
"""

from locmap._lazy import lazy_exports

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        "DEMO_LOCALIZERS": "config",
        "TABLE_COLUMNS": "config",
        "TRUE_MAP": "config",
        "LocalizerSpec": "config",
        "ModelSpec": "config",
        "StudyConfig": "config",
        "TrialsConfig": "config",
        "localizer_family": "config",
        "resolve_study": "config",
        "StageCache": "cache",
        "strip_errors": "stages",
        "StudyResult": "run",
        "run_study": "run",
    },
)
