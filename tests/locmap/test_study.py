"""The study pipeline: a cut-down study end to end, caching and resuming, config checks."""

import csv
import math
from pathlib import Path

import numpy as np
import pytest

from locmap.bench import bench_localize, format_table
from locmap.cli import main
from locmap.config import from_dict, load_config, replace
from locmap.errors import ConfigError, UnknownNameError
from locmap.study import (
    TABLE_COLUMNS,
    LocalizerSpec,
    ModelSpec,
    StudyConfig,
    localizer_family,
    resolve_study,
    run_study,
    strip_errors,
)
from locmap.study.report import mean_over_seeds, read_csv, summary_markdown

CONFIGS = Path(__file__).resolve().parents[2] / "data" / "configs"

SMALL = {"drift_xy_per_m": 0.01, "drift_yaw_per_m": 0.001}
LARGE = {"drift_xy_per_m": 0.1, "drift_yaw_per_m": 0.01}


def tiny_study(**kw) -> StudyConfig:
    """tiny-v0 (12 trials), three localizers, the compact CNN for one epoch, one baseline."""
    base = StudyConfig(
        name="tiny",
        worlds=("tiny-v0",),
        seeds=(0,),
        localizers=(
            LocalizerSpec("ground-truth", "ground-truth"),
            LocalizerSpec("small", "perturbed-truth", SMALL),
            LocalizerSpec("large", "perturbed-truth", LARGE),
        ),
        models=(ModelSpec("compact", train={"epochs": 1, "batch_size": 8}),),
        baselines=("max-height",),
        workers=1,
        true_map=False,
    )
    return replace(base, **kw) if kw else base


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    root = tmp_path_factory.mktemp("study")
    first = run_study(tiny_study(), root, progress=False)
    again = run_study(tiny_study(), root, progress=False)
    return root, first, again


def test_tiny_study_table_columns_and_rows(tiny):
    root, _first, _ = tiny
    table = root / "tiny" / "table.csv"
    with open(table, newline="") as fh:
        header = next(csv.reader(fh))
    assert tuple(header) == TABLE_COLUMNS
    rows = read_csv(table)
    # 3 localizers x (compact CNN + max-height ordinary + optimal)
    assert len(rows) == 9
    assert {(r["localizer"], r["method"], r["fit"]) for r in rows} == {
        (loc, m, f)
        for loc in ("ground-truth", "small", "large")
        for m, f in (("compact", "trained"), ("max-height", "ordinary"), ("max-height", "optimal"))
    }
    for r in rows:
        assert r["world"] == "tiny-v0" and r["seed"] == 0.0
        assert 0.0 <= r["accuracy"] <= 1.0
        assert r["n_test"] >= 1
        assert math.isfinite(r["map_rmse_m"]) and 0 < r["coverage"] <= 1
        assert math.isfinite(r["time_rmse_s"])


def test_tiny_study_ate_and_map_error_order(tiny):
    _, first, _ = tiny
    by = {r["localizer"]: r for r in first.rows if r["method"] == "compact"}
    gt, small, large = by["ground-truth"], by["small"], by["large"]
    assert gt["ate_rmse_m"] < 1e-9 < small["ate_rmse_m"] < large["ate_rmse_m"]
    # the 3-D ATE of the mapped poses: zero for the truth, never below the planar ATE
    assert gt["ate_3d_rmse_m"] < 1e-9
    for r in (small, large):
        assert r["ate_3d_rmse_m"] >= r["ate_rmse_m"] - 1e-12
    # a worse localizer gives a worse map (the poses are the only difference)
    assert gt["map_rmse_m"] < large["map_rmse_m"]
    assert gt["family"] == "ground-truth" and small["family"] == "perturbed-truth"


def test_rerun_hits_the_cache_and_gives_the_same_table(tiny):
    _root, first, again = tiny
    assert sum(first.cache_misses.values()) > 0
    assert again.cache_misses == {}
    # every stage of the first run was found again
    for stage in ("trials", "explore", "localize", "map", "strips", "model", "baselines"):
        assert again.cache_hits.get(stage, 0) >= first.cache_misses.get(stage, 0) > 0
    assert again.rows == first.rows


def test_outputs_carry_config_summary_and_plots(tiny):
    root, first, _ = tiny
    out = root / "tiny"
    resolved = (out / "config.resolved.toml").read_text()
    assert 'name = "tiny"' in resolved and "tiny-v0" in resolved
    loaded = load_config(out / "config.resolved.toml", StudyConfig)
    assert loaded == tiny_study()
    summary = (out / "summary.md").read_text()
    assert "| tiny-v0 | large |" in summary and "compact acc" in summary
    for name in ("accuracy_vs_ate", "time_rmse_vs_ate", "map_error_vs_ate"):
        assert first.files["plots"][name].stat().st_size > 10_000
    assert (out / "trajectories_tiny-v0.png").exists()
    assert (out / "strip_views_tiny-v0.png").exists()
    # every stage folder records what made it
    rec = next((root / "cache" / "localize").glob("*/_stage.json"))
    assert '"name"' in rec.read_text()


def test_strip_views_read_the_coverage_files_and_pick_what_the_strips_do(tiny, tmp_path):
    """The unknown-cell counts of coverage.npz pick the same strip as the strips themselves."""
    import shutil

    from locmap.study.report import _strip_views
    from locmap.study.stages import COVERAGE_FILE
    from traversability.data.dataset_io import read_strip_dataset
    from traversability.data.geometry import count_unknown

    root, _first, _ = tiny
    folders = sorted((root / "cache" / "strips").glob("*/strips.h5"))
    assert len(folders) >= 2
    for f in folders:  # every strips stage keeps its strips' unknown cells
        with np.load(f.parent / COVERAGE_FILE, allow_pickle=False) as z:
            ds = read_strip_dataset(f)
            np.testing.assert_array_equal(z["unknown_cells"], count_unknown(ds.strips))
            np.testing.assert_array_equal(z["trial_id"], ds.trial_id)
    # the true map's strips and two maps', with and without the counts (an older cache)
    outcomes = [
        {"rows": [{"seed": 0, "localizer": f"map{k}"}], "strips": str(f)}
        for k, f in enumerate(folders[1:3])
    ]
    new = _strip_views(outcomes, 0, folders[0])
    old_dir = tmp_path / "old"
    for k, o in enumerate(outcomes):
        dst = old_dir / str(k)
        shutil.copytree(Path(o["strips"]).parent, dst)
        with np.load(dst / COVERAGE_FILE, allow_pickle=False) as z:
            kept = {n: z[n] for n in z.files if n != "unknown_cells"}
        np.savez(dst / COVERAGE_FILE, **kept)
        o["strips"] = str(dst / "strips.h5")
    old = _strip_views(outcomes, 0, folders[0])
    assert new[1] == old[1] and set(new[0]) == set(old[0]) == {"true-map", "map0", "map1"}
    for label in new[0]:
        np.testing.assert_array_equal(new[0][label], old[0][label])


def test_intervals_agree_with_the_table_and_are_written(tiny):
    root, first, again = tiny
    out = root / "tiny"
    table = {(r["localizer"], r["method"], r["fit"]): r for r in first.rows}
    iv = first.intervals
    assert len(iv["rows"]) == len(table)
    for r in iv["rows"]:
        t = table[(r["localizer"], r["method"], r["fit"])]
        # the point estimates are the table's scores (one seed: the same number)
        for k in ("accuracy", "auc", "time_rmse_s"):
            if t[k] is None or not math.isfinite(t[k]):  # e.g. an AUC with one class
                assert not math.isfinite(r[k]), k
                continue
            assert r[k] == pytest.approx(t[k], abs=1e-9), k
            assert r[f"{k}_low"] <= r[k] + 1e-12 <= r[f"{k}_high"] + 2e-12
        assert r["n_test"] == t["n_test"]
        # the ground-truth and perturbed maps are hole-filled nowhere they measured: 0..n
        assert 0 <= r["n_covered"] <= r["n_test"]
    for name in ("intervals.csv", "gaps.csv", "budgets.csv", "curves.csv", "headline.txt"):
        assert (out / name).is_file(), name
    # the lines against each error axis, over the tiny study's three localizer maps
    curves = read_csv(out / "curves.csv")
    assert {c["axis"] for c in curves} == {"log10_ate_m", "map_rmse_cm", "strip_rmse_cm"}
    assert all(c["n_maps"] == 3 for c in curves if c["method"] == "compact")
    assert "per cm of strip RMSE" in (out / "summary.md").read_text()
    assert first.headlines and first.headlines[0].startswith("tiny-v0: compact CNN")
    assert (out / "headline.txt").read_text() == "".join(h + "\n" for h in first.headlines)
    assert (out / "scores_vs_ate_tiny-v0.png").stat().st_size > 10_000
    assert (out / "scores_vs_strip_rmse_tiny-v0.png").stat().st_size > 10_000
    assert "95 % intervals" in (out / "summary.md").read_text()
    # the bootstrap is seeded: a re-run writes the same bytes
    assert repr(again.intervals["rows"]) == repr(iv["rows"])  # repr: NaN equals NaN


def test_variance_channel_end_to_end(tmp_path):
    """A CNN that reads the map's variance as a second channel, beside the height-only one."""
    models = (
        ModelSpec("compact", tasks=("classification",), train={"epochs": 1, "batch_size": 8}),
        ModelSpec("compact", label="compact+var", tasks=("classification",),
                  train={"epochs": 1, "batch_size": 8, "use_variance": True}),
    )  # fmt: skip
    cfg = tiny_study(
        localizers=(LocalizerSpec("large", "perturbed-truth", LARGE),),
        true_map=True,
        models=models,
        baselines=(),
        n_boot=100,
    )
    res = run_study(cfg, tmp_path, progress=False)
    rows = {(r["localizer"], r["method"]): r for r in res.rows}
    assert set(rows) == {(m, c) for m in ("true-map", "large") for c in ("compact", "compact+var")}
    for r in rows.values():
        assert 0.0 <= r["accuracy"] <= 1.0
    # the variance channel's model is the one with two input channels
    from traversability.data.dataset_io import read_strip_dataset

    strips = next((tmp_path / "cache" / "strips").glob("*/strips.h5"))
    ds = read_strip_dataset(strips)
    assert ds.variance is not None and ds.variance.shape == ds.strips.shape
    assert np.all(ds.variance >= 0)
    recs = [p.read_text() for p in (tmp_path / "cache" / "model").glob("*/_stage.json")]
    assert sum('"use_variance": true' in r for r in recs) == 2  # one per map
    # the variance model against the height-only one, paired, per map
    mg = {(g["localizer"], g["metric"]): g for g in res.intervals["model_gaps"]}
    iv = {(r["localizer"], r["method"]): r for r in res.intervals["rows"]}
    for loc in ("true-map", "large"):
        g = mg[(loc, "accuracy")]
        assert g["model"] == "compact+var" and g["against"] == "compact"
        want = iv[(loc, "compact+var")]["accuracy"] - iv[(loc, "compact")]["accuracy"]
        assert g["gap"] == pytest.approx(want, abs=1e-12)
        assert g["gap_low"] <= g["gap"] + 1e-12 and g["gap"] <= g["gap_high"] + 1e-12
    assert (tmp_path / "tiny" / "model_gaps.csv").is_file()


def test_a_height_estimating_localizers_z_variances_reach_the_map(tmp_path):
    """EKF-SLAM's per-step height variances are kept and are the poses' z in the variance layer."""
    from locmap.heightmap import HeightMap
    from locmap.sensorlog import read_sensorlog
    from locmap.trajectory import read_tum
    from mapping.build import build_map

    cfg = tiny_study(localizers=(LocalizerSpec("ekf-slam", "ekf-slam"),), models=())
    run_study(cfg, tmp_path, progress=False)
    loc_dir = next((tmp_path / "cache" / "localize").glob("*/"))
    z_var = np.load(loc_dir / "z_variances.npy", allow_pickle=False)
    explore = next((tmp_path / "cache" / "explore").glob("*/log.h5"))
    log = read_sensorlog(explore)
    assert z_var.shape == (log.n_steps,) and np.all(np.isfinite(z_var)) and z_var.max() > 0
    traj = read_tum(loc_dir / "trajectory.tum")
    covs = np.load(loc_dir / "covariances.npy", allow_pickle=False)
    res = resolve_study(cfg)
    with_z = build_map(log, traj, res.map, covariances=covs, height_variances=z_var).height_map
    without = build_map(log, traj, res.map, covariances=covs).height_map
    study_map = HeightMap.load(next((tmp_path / "cache" / "map").glob("*/map.npz")))
    np.testing.assert_array_equal(study_map.layers["variance"], with_z.layers["variance"])
    assert np.nanmean(with_z.layers["variance"]) > np.nanmean(without.layers["variance"])


@pytest.mark.parametrize(
    "change, match",
    [({"n_boot": 10}, "n_boot"), ({"coverage_threshold": 1.5}, "coverage_threshold")],
)
def test_bad_interval_settings_fail_before_any_work(tmp_path, change, match):
    with pytest.raises(ConfigError, match=match):
        run_study(tiny_study(**change), tmp_path, progress=False)
    assert not (tmp_path / "cache").exists()


def test_a_given_trial_file_is_verified_and_gives_the_same_table(tiny, tmp_path):
    root, first, _ = tiny
    trials = next((root / "cache" / "trials").glob("*/trials.h5"))
    cfg = replace(tiny_study(), **{"trials.file": str(trials), "trials.verify": 2})
    res = run_study(cfg, tmp_path, progress=False)
    assert repr(res.rows) == repr(first.rows)
    rec = next((tmp_path / "cache" / "trials").glob("*/_stage.json")).read_text()
    assert '"verified"' in rec


@pytest.mark.parametrize(
    "change, match",
    [
        ({"trials.shipped": "always"}, "no shipped trial set for world 'tiny-v0'"),
        ({"trials.shipped": "sometimes"}, r"shipped.*sometimes"),
        ({"trials.file": "/no/such/trials.h5"}, "trials.file"),
        ({"trials.verify": -1}, "trials.verify"),
    ],
)
def test_bad_trial_sources_fail_before_any_work(tmp_path, change, match):
    with pytest.raises(ConfigError, match=match):
        run_study(replace(tiny_study(), **change), tmp_path, progress=False)
    assert not (tmp_path / "cache").exists()


def test_changing_one_localizer_recomputes_only_its_chain(tiny, tmp_path):
    root, _first, _ = tiny
    cfg = tiny_study(
        localizers=(
            LocalizerSpec("ground-truth", "ground-truth"),
            LocalizerSpec("small", "perturbed-truth", SMALL),
            LocalizerSpec("medium", "perturbed-truth", {"drift_xy_per_m": 0.05}),
        )
    )
    res = run_study(cfg, root, progress=False)
    # only the new localizer's localize, map, strips, model (x2 tasks) and baselines ran
    assert res.cache_misses == {
        "localize": 1,
        "map": 1,
        "strips": 1,
        "model": 2,
        "baselines": 1,
    }


def test_crashed_study_resumes_from_finished_stages(tmp_path, monkeypatch):
    import traversability.learn.baselines as bl

    def boom(*a, **k):
        raise RuntimeError("simulated crash")

    cfg = tiny_study(localizers=(LocalizerSpec("ground-truth", "ground-truth"),))
    monkeypatch.setattr(bl, "run_baselines", boom)
    with pytest.raises(RuntimeError, match="simulated crash"):
        run_study(cfg, tmp_path, progress=False)
    assert not (tmp_path / "tiny" / "table.csv").exists()
    monkeypatch.undo()
    res = run_study(cfg, tmp_path, progress=False)
    assert res.cache_misses == {"baselines": 1}
    assert {"trials", "explore", "localize", "map", "strips", "model"} <= set(res.cache_hits)
    assert not list((tmp_path / "cache").glob("*/.*.tmp-*"))


def test_true_map_row(tmp_path):
    cfg = tiny_study(localizers=(), true_map=True, baselines=())
    res = run_study(cfg, tmp_path, progress=False)
    assert [r["localizer"] for r in res.rows] == ["true-map"]
    r = res.rows[0]
    assert r["ate_rmse_m"] == 0.0 and r["map_rmse_m"] == 0.0 and r["family"] == "true-map"
    assert "explore" not in res.cache_misses  # no localizer: no exploration


@pytest.mark.parametrize(
    "change, match, exc",
    [
        (
            {"localizers": (LocalizerSpec("x", "no-such"),)},
            r"localizers\[0\]\.name",
            UnknownNameError,
        ),
        (
            {"localizers": (LocalizerSpec("x", "perturbed-truth", {"drift": 1.0}),)},
            r"localizers\[0\]\.params",
            ConfigError,
        ),
        (
            {
                "localizers": (
                    LocalizerSpec("a", "ground-truth"),
                    LocalizerSpec("a", "dead-reckoning"),
                )
            },
            "unique",
            ConfigError,
        ),
        ({"worlds": ("no-world-v9",)}, r"worlds\[0\]", UnknownNameError),
        ({"models": (ModelSpec("nonet"),)}, r"models\[0\]\.model", UnknownNameError),
        ({"models": (ModelSpec(train={"seed": 3}),)}, r"models\[0\]\.train\.seed", ConfigError),
        ({"models": (ModelSpec(train={"epochs": "many"}),)}, "epochs", ConfigError),
        ({"baselines": ("magic",)}, r"baselines\[0\]", UnknownNameError),
        ({"explore": {"speed": 1.0}}, "speed", ConfigError),
        ({"map": {"resolution": "fine"}}, "resolution", ConfigError),
        ({"trials": {"params": {"drop": 1}}}, "drop", ConfigError),
        ({"localizers": (), "true_map": False}, "nothing to score", ConfigError),
    ],
)
def test_bad_study_configs_fail_before_any_work(tmp_path, change, match, exc):
    cfg = replace(tiny_study(), **{k: v for k, v in change.items() if k != "trials"})
    if "trials" in change:
        cfg = replace(cfg, **{"trials.params": change["trials"]["params"]})
    with pytest.raises(exc, match=match):
        run_study(cfg, tmp_path, progress=False)
    assert not (tmp_path / "tiny").exists() and not (tmp_path / "cache").exists()


def test_study_demo_toml_is_the_built_in_default():
    assert load_config(CONFIGS / "study-demo.toml", StudyConfig) == StudyConfig()


@pytest.mark.parametrize(
    "name",
    [
        "thesis-lunar",
        "thesis-mars",
        "study-full",
        "study-demo",
        "study-lunar-v2-1seed",
        "study-mars-v2-1seed",
        "study-terrain-height",
    ],
)
def test_shipped_study_configs_resolve(name):
    cfg = load_config(CONFIGS / f"{name}.toml", StudyConfig)
    assert cfg.name == name
    res = resolve_study(cfg)
    if name.startswith("thesis"):
        assert cfg.true_map and not cfg.localizers
        models = {m.model for m in cfg.models}
        assert {"resnet50", "resnetv2_50", "inception_v3", "inception_resnet_v2"} <= models
        assert len(res.train) == 2 * len(cfg.models)
    if name == "study-full":
        # issue 21's thesis-scale study: both calibrated worlds, the true map, a dial of at
        # least five levels, every SLAM filter but FastSLAM 1.0, two RSSI methods, 3 seeds
        names = [s.name for s in cfg.localizers]
        assert cfg.true_map and set(cfg.worlds) == {"lunar-v2", "mars-v2"} and len(cfg.seeds) == 3
        assert names.count("perturbed-truth") >= 5
        assert {"ground-truth", "dead-reckoning", "ekf-slam", "fastslam2", "isam2"} <= set(names)
        assert sum(n.startswith("rssi-") for n in names) >= 2
        # iSAM2 batched on the 97k-step coverage logs; an integer through the TOML
        (isam,) = [s for s in cfg.localizers if s.name == "isam2"]
        assert isam.params["update_every"] == 50 and type(isam.params["update_every"]) is int
    if name == "study-terrain-height":
        # issue 19's comparison: the demo's exploration and map, the localizers that cannot
        # observe z, no nets; terrain-relative height on by default ("auto")
        demo = load_config(CONFIGS / "study-demo.toml", StudyConfig)
        assert cfg.explore == demo.explore and cfg.map == demo.map
        # on the demo's terrain: lunar-demo-v2, the world it was published on, which the
        # demo's lunar-demo-v3 changes only in the settle and the contact solver
        from locmap.sim.registry import world_spec

        (here,) = (world_spec(w) for w in cfg.worlds)
        (there,) = (world_spec(w) for w in demo.worlds)
        assert (here.id, there.id) == ("lunar-demo-v2", "lunar-demo-v3")
        settle = {"id", "description", "settle_lowered_m", "solver_iterations"}
        assert {k: v for k, v in vars(here).items() if k not in settle} == {
            k: v for k, v in vars(there).items() if k not in settle
        }
        assert not cfg.models and not cfg.true_map and len(cfg.seeds) == 3
        assert {"dead-reckoning", "rssi-epfpg"} <= {s.name for s in cfg.localizers}
        assert res.map.terrain_height == "auto"


def test_strip_errors_closed_form():
    from traversability.data.dataset import StripDataset

    rng = np.random.default_rng(0)
    n = 4
    truth = rng.normal(0, 0.2, (n, 170, 80)).astype(np.float32)
    pattern = np.where(np.arange(80) % 2 == 0, 0.03, -0.03).astype(np.float32)
    offsets = np.array([0.5, -0.2, 0.0, 1.0], np.float32)
    est = truth + offsets[:, None, None] + pattern[None, None, :]
    est[3, :, :50] = np.nan  # 37.5 % known: below min_known, left out of the RMSE
    ds = StripDataset(
        strips=truth,
        success=np.ones(n, bool),
        time_s=np.full(n, 3.0, np.float32),
        fail_type=np.zeros(n, np.int8),
        start_pose=np.zeros((n, 3)),
        trial_id=np.arange(n),
        cell=np.zeros((n, 2), np.int64),
        heading_index=np.zeros(n, np.int64),
    )
    e = strip_errors(est, ds)
    assert e["strip_rmse_m"] == pytest.approx(0.03, rel=1e-4)
    assert e["strip_offset_m"] == pytest.approx(np.sqrt(np.mean(offsets[:3] ** 2)), rel=1e-4)
    assert e["strip_coverage"] == pytest.approx((3 + 30 / 80) / 4)


def test_mean_over_seeds_and_summary():
    rows = []
    for seed, ate, acc in ((0, 0.1, 0.8), (1, 0.3, 0.9)):
        rows.append(
            {"world": "w", "seed": seed, "localizer": "a", "family": "f", "method": "compact",
             "kind": "cnn", "fit": "trained", "ate_rmse_m": ate, "accuracy": acc,
             "map_rmse_m": 0.02, "time_rmse_s": float("nan")}
        )  # fmt: skip
    m = mean_over_seeds(rows, ("ate_rmse_m", "accuracy", "time_rmse_s"))
    assert len(m) == 1 and m[0]["n_seeds"] == 2
    assert m[0]["ate_rmse_m"] == pytest.approx(0.2)
    assert m[0]["ate_rmse_m_std"] == pytest.approx(np.std([0.1, 0.3], ddof=1))
    assert math.isnan(m[0]["time_rmse_s"])
    text = summary_markdown(rows, tiny_study())
    assert "| w | a | 0.200 ± 0.141 |" in text and "85.0 ± 7.1" in text


def test_localizer_family():
    assert localizer_family("isam2") == "slam" and localizer_family("rssi-knn") == "rssi"
    assert LocalizerSpec("x", "fastslam1").family_name() == "slam"
    assert LocalizerSpec("x", "fastslam1", family="mine").family_name() == "mine"


def test_study_cli_errors_and_help(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text('name = "b"\n[[localizers]]\nlabel = "x"\nname = "no-such"\n')
    assert main(["study", "--config", str(bad), "--results", str(tmp_path / "r")]) == 2
    err = capsys.readouterr().err
    assert "unknown localizer 'no-such'" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "r").exists()
    bad.write_text("nmae = 3\n")
    assert main(["study", "--config", str(bad), "--results", str(tmp_path / "r")]) == 2
    assert "did you mean 'name'" in capsys.readouterr().err
    assert main(["demo", "--set", "workers=0", "--results", str(tmp_path / "r")]) == 2
    assert "workers" in capsys.readouterr().err


def test_study_cli_runs_a_config(tmp_path, capsys):
    cfg = tmp_path / "s.toml"
    cfg.write_text(
        'name = "cli"\nworlds = ["tiny-v0"]\ntrue_map = true\nlocalizers = []\n'
        'baselines = ["mean-height"]\nworkers = 1\n'
        '[[models]]\nmodel = "compact"\ntasks = ["classification"]\ntrain = { epochs = 1 }\n'
    )
    assert main(["study", "--config", str(cfg), "--results", str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "| tiny-v0 | true-map |" in out and "table:" in out
    assert (tmp_path / "cli" / "table.csv").exists()


def test_format_table():
    text = format_table([{"a": "x", "b": 0.123456}, {"a": "y", "b": 2.0}])
    assert text.splitlines() == ["| a | b |", "|---|---|", "| x | 0.1235 |", "| y | 2 |"]
    assert format_table([]) == "(no results)"


def test_bench_localize_on_synthetic_log():
    rows = bench_localize(None, ["ground-truth"], repeats=1)
    assert rows[0]["steps"] == 600 and np.isfinite(rows[0]["ms_per_step"])


def test_study_config_from_dict_rejects_unknown_keys():
    with pytest.raises(ConfigError, match="did you mean 'seeds'"):
        from_dict(StudyConfig, {"seed": [1]})


@pytest.mark.slow
def test_same_config_same_table_bytes_from_separate_caches(tmp_path):
    cfg = tiny_study(localizers=(LocalizerSpec("small", "perturbed-truth", SMALL),))
    a = run_study(cfg, tmp_path / "a", progress=False)
    b = run_study(cfg, tmp_path / "b", progress=False)
    assert sum(b.cache_hits.values()) == 0  # nothing shared: both computed everything
    assert (a.out_dir / "table.csv").read_bytes() == (b.out_dir / "table.csv").read_bytes()


def test_parallel_workers_give_the_serial_table(tiny, tmp_path):
    _, first, _ = tiny
    res = run_study(tiny_study(workers=2), tmp_path, progress=False)
    assert res.rows == first.rows


def test_two_rounds_keep_the_rows_in_chain_order(tmp_path):
    # explorations and true-map chains run in a first round, the localizer chains in a
    # second: the table still lists world, seed, then the true map and the localizers
    cfg = tiny_study(
        seeds=(0, 1), true_map=True, localizers=(LocalizerSpec("small", "perturbed-truth", SMALL),)
    )
    serial = run_study(cfg, tmp_path / "serial", progress=False)
    parallel = run_study(replace(cfg, workers=2), tmp_path / "parallel", progress=False)
    assert parallel.rows == serial.rows
    assert [(r["seed"], r["localizer"]) for r in serial.rows if r["fit"] == "trained"] == [
        (0, "true-map"),
        (0, "small"),
        (1, "true-map"),
        (1, "small"),
    ]
    assert parallel.cache_misses["explore"] == 2 and parallel.stage_seconds["explore"] > 0


@pytest.mark.slow
def test_dask_local_cluster_runs_the_chains(tiny, tmp_path):
    _, first, _ = tiny
    cfg = tiny_study(
        localizers=(LocalizerSpec("small", "perturbed-truth", SMALL),), scheduler="local-cluster"
    )
    res = run_study(cfg, tmp_path, progress=False)
    assert res.rows == [r for r in first.rows if r["localizer"] == "small"]


def test_model_stage_key_leaves_the_new_training_options_out_at_their_old_values():
    """ema_decay off and shift_cells 0 train as before: the cached nets' keys stay valid."""
    from locmap.config import to_dict
    from locmap.study.stages import model_inputs
    from traversability.learn.train import TrainConfig

    old = TrainConfig(shift_cells=0)  # the training defaults before stop 36
    before = to_dict(old)
    del before["ema_decay"], before["shift_cells"]
    assert model_inputs(old, 0)["train"] == before
    assert "ema_decay" not in old.identity() and "shift_cells" not in old.identity()
    # the default since stop 36 (one-cell shifts) is another training: another key
    assert model_inputs(TrainConfig(), 0)["train"] == {**before, "shift_cells": 1}
    assert TrainConfig().identity()["shift_cells"] == 1
    changed = model_inputs(TrainConfig(ema_decay=0.99, shift_cells=2), 0)["train"]
    assert (changed["ema_decay"], changed["shift_cells"]) == (0.99, 2)


def test_map_stage_key_leaves_a_new_option_out_at_its_old_value():
    """terrain_anchor_m at inf (no anchor) keeps the map key of before (cached maps valid)."""
    import math

    from locmap.config import to_dict
    from locmap.study.stages import _map_key
    from mapping.build import MapConfig

    before = to_dict(MapConfig())
    del before["terrain_anchor_m"]
    assert _map_key(MapConfig()) == before
    assert _map_key(MapConfig(terrain_anchor_m=None)) == before
    anchored = _map_key(MapConfig(terrain_anchor_m=30.0))
    assert anchored["terrain_anchor_m"] == 30.0 and anchored != before
    assert MapConfig().terrain_anchor_m == math.inf
