"""The RSSI methods: one registry of every estimator the package offers, and its facts.

Every consumer looks a method up here instead of naming it: model files find the class of
a stored network (:mod:`rssi.network`), the ``rssi-*`` localizers build their fix regressor
and their parameters from it (:mod:`rssi.localizer`), and the benchmark builds and labels
its estimators (:mod:`rssi.benchmark`). A new estimator is one :func:`register_method` call
(for a localizer under its own name, add the entry point ``rssi-<name> =
"rssi.localizer:rssi_<name>"`` to ``locmap.localizers`` as well, or
:func:`locmap.localization.register` it).

The registry's entries are the regressors (lazy ``"module:attr"`` references, resolved on
first use, so that importing this module imports no estimator); their metadata:

``summary`` : str
    One line on what the method is.
``family`` : {"network", "knn", "multilateration", "reference"}
    ``network``: the shared feed-forward network of :mod:`rssi.network` (its model files,
    its training curves); ``knn`` and ``multilateration`` have model files of their own;
    ``reference`` is scored by the benchmark only.
``regressor``, ``classifier`` : str or None
    ``"module:attr"`` references of the estimator classes (or factories).
``order`` : int
    Position in listings, tables and the benchmark's default run.
``label`` : str
    The name in plots.
``seeded`` : bool
    The estimator takes ``random_state``.
``fill`` : bool
    The estimator sees "not heard" replaced by a fill value; False: it takes the NaN
    readings and says which give a fix (``positions_ok(X) -> (N,) bool``).
``needs_anchors`` : bool
    The estimator takes the anchor positions (``anchors``).
``localizer`` : dict or None
    Defaults of the estimator parameters of the ``rssi-<name>`` localizer, in signature
    order (None: no localizer).
``localizer_summary`` : str or None
    The first line of that localizer factory's docstring.
``localizer_hook`` : callable or None
    ``hook(params) -> params`` applied to the localizer's estimator parameters (coercions
    of TOML values).
``bench`` : str or None
    Name in the benchmark (its rows, ``BenchConfig.methods``); None: not benchmarked.
``bench_params`` : callable or None
    ``bench_params(config, seed, classifier) -> kwargs`` of the benchmark's estimator
    (``config`` a :class:`~rssi.benchmark.BenchConfig`).
"""

from __future__ import annotations

from collections.abc import Callable

from locmap.errors import ConfigError
from locmap.registry import Registry, resolve_reference

__all__ = [
    "RSSI_METHODS",
    "check_method_params",
    "method_names",
    "network_class",
    "register_method",
    "validate_estimator",
]

#: Name -> regressor (lazy reference), with the metadata of the module docstring.
RSSI_METHODS: Registry = Registry("RSSI method")

_FAMILIES = ("network", "knn", "multilateration", "reference")


def register_method(
    name: str,
    *,
    summary: str,
    family: str,
    regressor: str,
    classifier: str | None = None,
    order: int = 1000,
    label: str | None = None,
    seeded: bool = True,
    fill: bool = True,
    needs_anchors: bool = False,
    localizer: dict | None = None,
    localizer_summary: str | None = None,
    localizer_hook: Callable[[dict], dict] | None = None,
    bench: str | None = None,
    bench_params: Callable[..., dict] | None = None,
    overwrite: bool = False,
) -> None:
    """Register an RSSI method (see the module docstring for the fields).

    Raises
    ------
    ConfigError
        An unknown family, or a reference that is not ``"module:attr"``.
    """
    if family not in _FAMILIES:
        raise ConfigError(
            f"RSSI method {name!r}: family must be one of {_FAMILIES}, got {family!r}"
        )
    for field, ref in (("regressor", regressor), ("classifier", classifier)):
        if ref is not None and (not isinstance(ref, str) or ":" not in ref):
            raise ConfigError(f"RSSI method {name!r}: {field} must be 'module:attr', got {ref!r}")
    if (bench is None) != (bench_params is None):
        raise ConfigError(f"RSSI method {name!r}: bench and bench_params go together")
    RSSI_METHODS.register(
        name,
        regressor,
        lazy=True,
        overwrite=overwrite,
        summary=summary,
        family=family,
        regressor=regressor,
        classifier=classifier,
        order=int(order),
        label=label or name,
        seeded=bool(seeded),
        fill=bool(fill),
        needs_anchors=bool(needs_anchors),
        localizer=None if localizer is None else dict(localizer),
        localizer_summary=localizer_summary,
        localizer_hook=localizer_hook,
        bench=bench,
        bench_params=bench_params,
    )


def method_names(role: str | None = None) -> tuple[str, ...]:
    """Registered method names in their ``order``.

    Parameters
    ----------
    role : {"localizer", "bench"} or None
        Only the methods that have this metadata set (a localizer, a benchmark entry).
    """
    picked = []
    for name in RSSI_METHODS.names():
        meta = RSSI_METHODS.metadata(name)
        if role is None or meta.get(role) is not None:
            picked.append((meta.get("order", 1000), name))
    return tuple(name for _, name in sorted(picked))


def network_class(class_name) -> type | None:
    """The network estimator class named ``class_name`` (as model files store it), or None."""
    if not isinstance(class_name, str):
        return None
    for name in method_names():
        meta = RSSI_METHODS.metadata(name)
        if meta.get("family") != "network":
            continue
        for ref in (meta.get("classifier"), meta.get("regressor")):
            if ref is not None and ref.rpartition(":")[2].rpartition(".")[2] == class_name:
                return resolve_reference(ref)
    return None


def validate_estimator(est) -> None:
    """Check an unfitted estimator's parameters as its ``fit`` would, without any data.

    The estimators here follow scikit-learn and check their parameters in ``fit``; this
    runs that check up front, so that a bad parameter fails before any training (of this
    estimator or of anything a command does first). The networks and multilateration have
    ``_validate_hyperparameters``; scikit-learn's own estimators (random forest) their
    ``_validate_params``.

    Raises
    ------
    ConfigError
        One line naming the parameter and what it may be.
    """
    check = getattr(est, "_validate_hyperparameters", None)
    if check is not None:
        check()
        return
    check = getattr(est, "_validate_params", None)
    if check is not None:
        try:
            check()
        except (TypeError, ValueError) as exc:  # scikit-learn's InvalidParameterError
            raise ConfigError(f"{type(est).__name__}: {exc}") from None


def check_method_params(
    name: str, params: dict, *, classifier: bool = False, random_state=0
) -> None:
    """Check the parameters of method ``name``'s estimator before anything is trained.

    Parameters
    ----------
    name : str
        A registered method.
    params : dict
        Its estimator's keyword parameters (without ``anchors`` and ``random_state``).
    classifier : bool
        Check the classifier instead of the regressor.
    random_state : int
        Given to seeded methods.

    Raises
    ------
    ConfigError
        An unknown method, a parameter the estimator does not take, or a bad value.
    """
    if name not in RSSI_METHODS:
        raise ConfigError(f"unknown RSSI method {name!r}; expected one of {method_names()}")
    meta = RSSI_METHODS.metadata(name)
    ref = meta["classifier" if classifier else "regressor"]
    if ref is None:
        raise ConfigError(
            f"RSSI method {name!r} has no {'classifier' if classifier else 'regressor'}"
        )
    kwargs = dict(params)
    if meta["seeded"]:
        kwargs["random_state"] = random_state
    if meta["needs_anchors"]:
        kwargs["anchors"] = None  # checked where they are known (fit)
    try:
        est = resolve_reference(ref)(**kwargs)
    except TypeError as exc:
        raise ConfigError(f"RSSI method {name!r}: {exc}") from None
    validate_estimator(est)


# ---------------------------------------------------------------------------------------
# the built-in methods (the benchmark's settings take a BenchConfig)


def _bench_bp(cfg, seed: int, classifier: bool) -> dict:
    return {"hidden_layer_sizes": (cfg.n_hidden,), "max_iter": cfg.bp_epochs, "random_state": seed}


def _bench_elm(cfg, seed: int, classifier: bool) -> dict:
    return {"n_hidden": cfg.elm_hidden, "alpha": 1e-3, "random_state": seed}


def _bench_fpg(cfg, seed: int, classifier: bool) -> dict:
    return {
        "n_hidden": cfg.n_hidden,
        "n_particles": cfg.n_particles,
        "max_iter": cfg.max_iter,
        "random_state": seed,
    }


def _bench_epfpg(cfg, seed: int, classifier: bool) -> dict:
    ep = {"n_particles": cfg.n_particles, "random_state": seed}
    if cfg.epfpg_hidden is not None:
        ep["n_hidden"] = cfg.epfpg_hidden
    if cfg.epfpg_iter is not None:
        ep["max_iter"] = cfg.epfpg_iter
    return ep


def _bench_knn(cfg, seed: int, classifier: bool) -> dict:
    return {"n_neighbors": 5, "classifier": classifier}


def _bench_rf(cfg, seed: int, classifier: bool) -> dict:
    return {"n_estimators": cfg.rf_trees, "random_state": seed, "n_jobs": 1}


def _bp_hook(params: dict) -> dict:
    import numbers

    # TOML gives a list (or one integer); anything else is left for the estimator's
    # check to name (hidden_layer_sizes: expected a non-empty sequence of integers >= 1)
    def whole(h):
        return int(h) if isinstance(h, numbers.Integral) and not isinstance(h, bool) else h

    hidden = params["hidden_layer_sizes"]
    if hasattr(hidden, "tolist") and not isinstance(hidden, str):  # a numpy array or scalar
        hidden = hidden.tolist()
    if isinstance(hidden, numbers.Integral) and not isinstance(hidden, bool):
        hidden = (hidden,)
    if isinstance(hidden, list | tuple):
        hidden = tuple(whole(h) for h in hidden)
    return {**params, "hidden_layer_sizes": hidden}


register_method(
    "bp",
    summary="back-propagation network (scikit-learn's MLP in the shared network structure)",
    family="network",
    regressor="rssi.bp:BPRegressor",
    classifier="rssi.bp:BPClassifier",
    order=10,
    label="BP",
    localizer={
        "hidden_layer_sizes": (32,),
        "activation": "tanh",
        "max_iter": 100,
        "batch_size": 64,
        "learning_rate_init": 0.01,
        "alpha": 1e-4,
    },
    localizer_summary="RSSI fixes from a back-propagation network, fused with odometry (EKF).",
    localizer_hook=_bp_hook,
    bench="bp",
    bench_params=_bench_bp,
)
register_method(
    "elm",
    summary="Extreme Learning Machine (random hidden layer, least-squares output)",
    family="network",
    regressor="rssi.elm:ELMRegressor",
    classifier="rssi.elm:ELMClassifier",
    order=20,
    label="ELM",
    localizer={"n_hidden": 100, "activation": "logistic", "alpha": 1e-3},
    localizer_summary="RSSI fixes from an Extreme Learning Machine, fused with odometry (EKF).",
    bench="elm",
    bench_params=_bench_elm,
)
register_method(
    "psogsa",
    summary="FPG: a network trained by the PSO-GSA swarm",
    family="network",
    regressor="rssi.psogsa:PSOGSARegressor",
    classifier="rssi.psogsa:PSOGSAClassifier",
    order=30,
    label="FPG (PSO-GSA)",
    localizer={"n_hidden": 20, "activation": "logistic", "n_particles": 100, "max_iter": 200},
    localizer_summary="RSSI fixes from a PSO-GSA (FPG) trained network, fused with odometry (EKF).",
    bench="fpg",
    bench_params=_bench_fpg,
)
register_method(
    "epfpg",
    summary="EP-FPG: PSO-GSA seeded with ELM solutions",
    family="network",
    regressor="rssi.epfpg:EPFPGRegressor",
    classifier="rssi.epfpg:EPFPGClassifier",
    order=40,
    label="EP-FPG",
    localizer={
        "n_hidden": 20,
        "activation": "logistic",
        "n_particles": 100,
        "max_iter": 200,
        "n_elm": 10,
        "elm_alpha": 1e-6,
        # the localizer's fix model keeps the thesis' plain MSE fitness and the authors'
        # gravity decay (EPFPGRegressor's default weight decay and alpha, chosen for the
        # UCI classification benchmark, are not used)
        "l2": 0.0,
        "alpha": 20.0,
    },
    localizer_summary=(
        "RSSI fixes from an EP-FPG (ELM-seeded PSO-GSA) network, fused with odometry (EKF)."
    ),
    bench="epfpg",
    bench_params=_bench_epfpg,
)
register_method(
    "knn",
    summary="k-nearest-neighbour fingerprinting on standardised readings (scikit-learn)",
    family="knn",
    regressor="rssi.conventional:knn_fingerprinting",
    classifier="rssi.conventional:knn_fingerprinting",
    order=50,
    label="kNN",
    seeded=False,
    localizer={"n_neighbors": 5, "weights": "distance"},
    localizer_summary=(
        "RSSI fixes by k-nearest-neighbour fingerprinting, fused with odometry (EKF)."
    ),
    bench="knn",
    bench_params=_bench_knn,
)
register_method(
    "multilateration",
    summary="path-loss multilateration by least squares (thesis Eq. 4.13)",
    family="multilateration",
    regressor="rssi.conventional:MultilaterationRegressor",
    order=60,
    label="multilateration",
    seeded=False,
    fill=False,
    needs_anchors=True,
    localizer={"p0_dbm": -40.0, "exponent": 2.5, "fit_path_loss": True, "min_anchors": 3},
    localizer_summary=(
        "RSSI fixes by path-loss multilateration (least squares), fused with odometry (EKF)."
    ),
)
register_method(
    "rf",
    summary="random forest (scikit-learn), a benchmark reference",
    family="reference",
    regressor="sklearn.ensemble:RandomForestRegressor",
    classifier="sklearn.ensemble:RandomForestClassifier",
    order=70,
    label="random forest",
    bench="rf",
    bench_params=_bench_rf,
)
