"""Traversability: labelled strips from physics trials, and the models that learn from them.

Two stages, two subpackages:

- :mod:`traversability.data`: trials -> strips -> dataset (plan, physics trials, resumable
  sharded collection, label repeatability, strip cutting, StripDataset, synthetic strips);
- :mod:`traversability.learn`: models and baselines, trained, fitted and scored on strip
  datasets (CNNs, checkpoints, the thesis' baselines, reports).

Every public name of both is re-exported here but imported lazily (on first use), so that
importing the package, or its CLI providers :mod:`traversability.data.cli` and
:mod:`traversability.learn.cli`, stays cheap: torch, timm, scikit-learn, h5py and pybullet load
only when a name that needs them is used.
"""

from __future__ import annotations

from locmap._lazy import lazy_exports
from traversability.data import _EXPORTS as _DATA
from traversability.learn import _EXPORTS as _LEARN

__getattr__, __dir__, __all__ = lazy_exports(
    __name__,
    {
        **{name: f"data.{module}" for name, module in _DATA.items()},
        **{name: f"learn.{module}" for name, module in _LEARN.items()},
    },
)
