"""Trained fix models by (method, parameters, survey): an LRU cache shared by the localizers.

Building a localizer again (a fresh instance in ``check_localizer``, a second run of a
study) reuses the model instead of training again. Deterministic: the key holds everything
training depends on, including ``random_state``.
"""

from __future__ import annotations

import hashlib
import json
import threading
from collections import OrderedDict

import numpy as np

from rssi.fixes import FixModel, check_survey, train_fix_model

__all__ = ["cached_fix_model"]

_CACHE: OrderedDict[str, FixModel] = OrderedDict()
_CACHE_SIZE = 16
_CACHE_LOCK = threading.Lock()


def _cache_key(method, survey, anchors, params, fill_dbm, holdout_fraction, random_state):
    h = hashlib.sha256()
    h.update(
        json.dumps(
            [method, params, float(fill_dbm), float(holdout_fraction), int(random_state)],
            sort_keys=True,
            default=str,
        ).encode()
    )
    for a in (*survey, anchors):
        if a is not None:
            a = np.ascontiguousarray(a, dtype=np.float64)
            h.update(str(a.shape).encode())
            h.update(a.tobytes())
    return h.hexdigest()


def cached_fix_model(
    method, survey, anchors, params, fill_dbm, holdout_fraction, random_state
) -> FixModel:
    """:func:`~rssi.fixes.train_fix_model`'s model, trained once per distinct input.

    Parameters
    ----------
    method, survey, anchors, params, fill_dbm, holdout_fraction, random_state
        As :func:`~rssi.fixes.train_fix_model` takes them (positionally here).

    Returns
    -------
    FixModel
        The cached model (the same object for the same inputs; do not modify it).
    """
    xy, rssi = check_survey(survey, anchors)
    key = _cache_key(method, (xy, rssi), anchors, params, fill_dbm, holdout_fraction, random_state)
    with _CACHE_LOCK:
        if key in _CACHE:
            _CACHE.move_to_end(key)
            return _CACHE[key]
    model = train_fix_model(
        method,
        (xy, rssi),
        anchors=anchors,
        params=params,
        fill_dbm=fill_dbm,
        holdout_fraction=holdout_fraction,
        random_state=random_state,
    )
    with _CACHE_LOCK:
        _CACHE[key] = model
        while len(_CACHE) > _CACHE_SIZE:
            _CACHE.popitem(last=False)
    return model
