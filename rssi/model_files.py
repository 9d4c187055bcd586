"""RSSI fix model files: ``.npz`` of arrays with a JSON header; loading never unpickles.

A network fix model stores its network as :func:`rssi.network.estimator_arrays` does; a
kNN model its training set (refitting rebuilds it exactly); a multilateration model its
path-loss parameters and anchors. Which layout a file has follows from its method's
``family`` in :data:`~rssi.methods.RSSI_METHODS`.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

from locmap._io import atomic_path, load_numpy
from locmap.errors import DatasetFormatError
from rssi.fixes import FixModel
from rssi.methods import RSSI_METHODS

__all__ = ["FIX_MODEL_FORMAT_VERSION", "load_fix_model", "save_fix_model"]

FIX_MODEL_FORMAT_VERSION = 1


def save_fix_model(model: FixModel, path: str | os.PathLike) -> Path:
    """Write a :class:`~rssi.fixes.FixModel` as ``.npz`` (arrays and a JSON header), atomically."""
    from sklearn.pipeline import Pipeline

    from rssi.network import NetworkEstimator, estimator_arrays

    header = {
        "format_version": FIX_MODEL_FORMAT_VERSION,
        "kind": "rssi-fix-model",
        "method": model.method,
        "fill_dbm": model.fill_dbm,
        "n_anchors": model.n_anchors,
        "holdout_rmse_m": model.holdout_rmse_m,
        "params": model.params,
    }
    arrays = {"fix_cov": np.asarray(model.cov, dtype=np.float64)}
    est = model.estimator
    if isinstance(est, NetworkEstimator):
        net_header, net_arrays = estimator_arrays(est)
        header["network"] = net_header
        arrays.update({f"net_{k}": v for k, v in net_arrays.items()})
    elif isinstance(est, Pipeline):  # kNN keeps no weights: store its training set
        knn = est.steps[-1][1]
        header["knn"] = {"n_neighbors": int(knn.n_neighbors), "weights": knn.weights}
        arrays.update(knn_X=model.train_data[0], knn_y=model.train_data[1])
    else:  # multilateration
        header["multilateration"] = {
            "p0_dbm": est.p0_dbm_,
            "exponent": est.exponent_,
            "receiver_height_m": float(est.receiver_height_m),
            "min_anchors": int(est.min_anchors),
            "not_heard_dbm": float(est.not_heard_dbm),
        }
        arrays.update(anchors=np.asarray(est.anchors, dtype=np.float64), mean_xy=est.train_mean_xy_)
    with atomic_path(path, suffix=".npz") as tmp:
        np.savez(tmp, header=np.asarray(json.dumps(header)), **arrays)
    return Path(path)


def _family(method) -> str | None:
    if isinstance(method, str) and method in RSSI_METHODS:
        return RSSI_METHODS.metadata(method)["family"]
    return None


def load_fix_model(path: str | os.PathLike) -> FixModel:
    """Read a model written by :func:`save_fix_model` (no pickle is executed)."""
    from rssi.conventional import MultilaterationRegressor, knn_fingerprinting
    from rssi.network import estimator_from_arrays

    path = Path(path)
    data = load_numpy(path, what=".npz model", missing="no such model file")
    with data:
        try:
            header = json.loads(str(data["header"]))
        except (KeyError, json.JSONDecodeError) as exc:
            raise DatasetFormatError(f"no JSON header ({exc})", path=path, field="header") from None
        if header.get("kind") != "rssi-fix-model":
            raise DatasetFormatError(
                f"not an RSSI fix model (kind {header.get('kind')!r})", path=path, field="header"
            )
        if header.get("format_version") != FIX_MODEL_FORMAT_VERSION:
            raise DatasetFormatError(
                f"format version {header.get('format_version')!r}, this reader knows "
                f"{FIX_MODEL_FORMAT_VERSION}",
                path=path,
                field="header",
            )
        method = header.get("method")
        family = _family(method)
        train_data = None
        try:
            if family == "network":
                net = {k[4:]: data[k] for k in data.files if k.startswith("net_")}
                est = estimator_from_arrays(header["network"], net, path=path)
            elif family == "knn":
                train_data = (np.asarray(data["knn_X"]), np.asarray(data["knn_y"]))
                # refitting a kNN (and its scaler) on the stored set rebuilds it exactly
                est = knn_fingerprinting(**header["knn"]).fit(*train_data)
            elif family == "multilateration":
                m = header["multilateration"]
                est = MultilaterationRegressor(
                    anchors=data["anchors"],
                    p0_dbm=m["p0_dbm"],
                    exponent=m["exponent"],
                    fit_path_loss=False,
                    receiver_height_m=m["receiver_height_m"],
                    min_anchors=m["min_anchors"],
                    not_heard_dbm=m["not_heard_dbm"],
                )
                est.p0_dbm_, est.exponent_ = float(m["p0_dbm"]), float(m["exponent"])
                est.train_mean_xy_ = np.asarray(data["mean_xy"], dtype=np.float64)
                est.n_features_in_ = len(est.anchors)
            else:
                raise DatasetFormatError(
                    f"unknown method {method!r}", path=path, field="header.method"
                )
            cov = np.asarray(data["fix_cov"], dtype=np.float64)
        except KeyError as exc:
            raise DatasetFormatError(f"missing entry {exc}", path=path) from None
    if cov.shape != (2, 2) or not np.all(np.isfinite(cov)):
        raise DatasetFormatError(
            "fix_cov must be a finite (2, 2) array", path=path, field="fix_cov"
        )
    return FixModel(
        method=method,
        estimator=est,
        cov=cov,
        fill_dbm=float(header["fill_dbm"]),
        n_anchors=int(header["n_anchors"]),
        holdout_rmse_m=float(header.get("holdout_rmse_m", float("nan"))),
        params=dict(header.get("params", {})),
        train_data=train_data,
    )
