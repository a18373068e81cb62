"""`cov2pose benchmark`, `cov2pose ablate` and `cov2pose figure1` on tiny data; the study tables by hand."""

from __future__ import annotations

import json

import numpy as np
import pytest

from cov2pose.engine.studies.ablation import STUDIES, render_study, summarise_study

TINY_SYNTH = ["synth.n_train=14", "synth.n_test=3", "synth.width=128", "synth.height=96", "synth.workers=1"]
TINY_MODEL = [
    "model.pretrained=false",
    "model.input_size=[64,96]",
    "trainer.max_epochs=1",
    "trainer.batch_size=4",
]
SMALL_SECOND_STAGE = ["demo.second_stage.size=48", "demo.second_stage.overrides=[trainer.max_epochs=1]"]
SECOND_STAGE = ["demo.second_stage.enabled=true", *SMALL_SECOND_STAGE, "data.objects=[1,4]"]


def test_benchmark_config_is_lm_like_with_four_kinds_of_object():
    from cov2pose.engine.config import load_config

    cfg = load_config("benchmark")
    scene = cfg.synth.scene
    assert cfg.synth.objects == ("duck", "cup", "bunny_plain", "printed_box")
    assert cfg.data.objects == (1, 2, 3, 4)
    assert scene.elevation == (0.0, 90.0) and scene.azimuth == (0.0, 360.0)
    assert scene.inplane[0] <= -45.0 and scene.inplane[1] >= 45.0
    assert scene.min_visib_fract <= 0.3 and cfg.synth.occluders >= 1
    assert cfg.optim.schedule == "cosine" and cfg.loss.kind == "symmetric"
    assert cfg.demo.second_stage.enabled  # two stages: the whole-image model is the crop model's detector
    quick = load_config("benchmark", list(cfg.demo.quick))  # --quick: one epoch of each stage
    assert quick.trainer.max_epochs == 1 and quick.demo.second_stage.overrides == ("trainer.max_epochs=1",)


def test_the_first_stage_gets_its_share_of_the_budget_only_in_two_stages(tmp_path):
    """benchmark.yaml's single stage (cov2pose train) trains 8 epochs; `cov2pose benchmark` with the second
    stage trains the first 3; the command line's overrides win over that share."""
    from cov2pose.engine.config import load_config
    from cov2pose.engine.studies.demo import BENCHMARK, demo_config

    assert load_config("benchmark").trainer.max_epochs == 8
    assert demo_config(tmp_path, [], [], False, BENCHMARK).trainer.max_epochs == 3
    single = demo_config(tmp_path, [], ["demo.second_stage.enabled=false"], False, BENCHMARK)
    assert single.trainer.max_epochs == 8
    assert demo_config(tmp_path, [], ["trainer.max_epochs=2"], False, BENCHMARK).trainer.max_epochs == 2
    assert demo_config(tmp_path, ["trainer.max_epochs=1"], [], False, BENCHMARK).trainer.max_epochs == 1


def test_benchmark_runs_end_to_end_and_reports_each_object(tmp_path):
    from cov2pose.engine.studies.demo import BENCHMARK, run_demo

    out = tmp_path / "bench"
    overrides = [*TINY_SYNTH, *TINY_MODEL, *SMALL_SECOND_STAGE]
    metrics = run_demo(out, overrides=overrides, progress=False, pipeline=BENCHMARK)
    assert set(metrics["per_object"]) == set(metrics["first_stage"]["per_object"]) == {"1", "2", "3", "4"}
    assert (out / "results_first_stage.csv").is_file() and (out / "second_stage" / "boxes.json").is_file()
    info = json.loads((out / "data" / "models" / "models_info.json").read_text())
    assert "symmetries_continuous" in info["2"] and "symmetries_continuous" not in info["1"]
    assert not any(key.startswith("symmetries") for key in info["4"])  # the printed box: its print breaks all
    assert metrics["per_object"]["2"]["symmetric"] and not metrics["per_object"]["1"]["symmetric"]
    stages = {"train obj 1", "train obj 2", "train obj 3", "train obj 4", "evaluate", "second stage"}
    assert stages <= set(metrics["timing_s"])
    report = (out / "report.md").read_text()
    assert "cov2pose benchmark" in report and "train obj 4" in report
    assert json.loads((out / ".cov2pose.json").read_text())["command"] == "benchmark"
    assert not (out / ".cov2pose-benchmark").exists()  # the one marker; the old one is only recognised
    # the synthetic data has depth: the BOP AR with all three errors, per object and over all targets
    for scores in (*metrics["per_object"].values(), metrics["mean"]):
        assert all(0.0 <= scores[k] <= 100.0 for k in ("ar", "ar_vsd", "ar_mssd", "ar_mspd"))
    assert "| AR | AR_VSD | AR_MSSD | AR_MSPD |" in report and "| all targets |" in report


def _run(metric_value, rot=10.0):
    return {
        "mean": {"add(-s)": metric_value, "rotation_error_deg_mean": rot, "translation_error_mm_mean": 5.0},
        "per_object": {"1": {"add(-s)": metric_value}},
        "train_s": 2.0,
        "inference_ms_per_image": 1.0,
        "reeig_lifted_fraction": {"1": 0.25},
    }


def test_study_table_is_mean_and_sample_std_over_seeds():
    study = STUDIES["paper"]
    runs = {("full", 0): _run(10.0), ("full", 1): _run(20.0), ("full", 2): _run(30.0)}
    runs |= {("A_euclidean_mlp", s): _run(v) for s, v in enumerate((19.0, 20.0, 21.0))}
    table = summarise_study(study, runs)
    full = table["variants"]["full"]
    assert full["add(-s)"] == {"mean": 20.0, "std": pytest.approx(np.std([10, 20, 30], ddof=1))}
    assert full["paper"] == 76.8 and full["reeig_lifted_fraction"] == 0.25
    [pair] = table["ordering"]
    assert pair["pair"] == "full > A_euclidean_mlp" and pair["gap"] == 0.0 and not pair["holds"]
    assert not pair["exceeds_spread"]
    text = render_study("paper", study, table)
    assert "| full | 20.0 ± 10.0 |" in text and "76.8" in text and "does not hold" in text


def test_an_unknown_variant_is_refused_before_anything_is_written(tmp_path):
    from cov2pose.engine.config import load_config
    from cov2pose.engine.studies.ablation import run_study

    with pytest.raises(ValueError, match="--variants nope: unknown"):
        run_study(load_config("demo"), "paper", tmp_path / "s", variants=["nope"])
    assert not (tmp_path / "s").exists()


def test_ablation_study_runs_variants_by_seeds_and_resumes(tmp_path, monkeypatch):
    from cov2pose.engine.config import load_config
    from cov2pose.engine.studies.ablation import run_study
    from cov2pose.engine.training import run as training

    base = load_config(
        "demo", [*TINY_SYNTH, *TINY_MODEL, "trainer.progress_bar=false", "trainer.log_every_n_steps=1"]
    )
    out = tmp_path / "study"
    table = run_study(base, "paper", out, seeds=[0], variants=["full", "no_reeig"], progress=False)
    assert set(table["variants"]) == {"full", "no_reeig"}
    assert all(v["seeds"] == 1 for v in table["variants"].values())
    assert table["variants"]["no_reeig"]["reeig_lifted_fraction"] is None
    assert table["variants"]["full"]["reeig_lifted_fraction"] is not None
    for variant in ("full", "no_reeig"):
        for seed in (0,):
            run = out / "runs" / variant / f"seed{seed}"
            assert (run / "results.csv").is_file() and (run / "metrics.json").is_file()
    assert len(list((out / "feature_cache").iterdir())) >= 1  # one shared cache for every run
    assert (out / "study.png").is_file() and "no_reeig" in (out / "study.md").read_text()

    def no_training(*args, **kwargs):
        raise AssertionError("a finished run was trained again")

    monkeypatch.setattr(training, "train_object", no_training)
    assert run_study(base, "paper", out, seeds=[0], variants=["full", "no_reeig"], progress=False) == table


def test_figure1_command_compares_fixed_and_random_backgrounds(tmp_path):
    from cov2pose.engine.config import load_config
    from cov2pose.engine.studies.figure1 import run_figure1

    cfg = load_config("benchmark", ["synth.width=128", "synth.height=96", "synth.workers=1", *TINY_MODEL])
    summary = run_figure1(cfg, tmp_path / "f1", images=12, bins=4, bootstrap=20, progress=False)
    assert set(summary["settings"]) == {"fixed", "random"}
    for result in summary["settings"].values():
        low, high = result["log_euclidean_spearman_ci"]
        assert low <= result["log_euclidean_spearman"] + 0.05 and high >= low
        assert result["verdict"].startswith(("holds", "does not hold"))
    assert (tmp_path / "f1" / "figure1_fixed.png").is_file() and (tmp_path / "f1" / "figure1.md").is_file()
    assert summary["feature_map"] == [2, 3]  # 64 x 96 at stride 32
    fixed = summary["settings"]["fixed"]
    lead = fixed["log_euclidean_spearman"] - fixed["cosine_spearman"]
    low, high = fixed["log_euclidean_minus_cosine_spearman_ci"]
    row = (tmp_path / "f1" / "figure1.md").read_text().splitlines()[4]
    assert row.startswith("| fixed |") and f"{lead:.3f} [{low:.3f}, {high:.3f}]" in row


def test_figure1_at_544_by_544_studies_the_papers_289_by_289_covariances(tmp_path):
    """The paper's N = 289: Lite0 (stride 32) maps 544 x 544 to 17 x 17 (issue 16, section 3)."""
    from cov2pose.engine.config import load_config
    from cov2pose.engine.studies.figure1 import run_figure1

    tiny = ["synth.width=128", "synth.height=96", "synth.workers=1", "model.pretrained=false"]
    cfg = load_config("benchmark", [*tiny, "model.input_size=[544,544]"])
    summary = run_figure1(cfg, tmp_path / "f1", images=3, bins=2, bootstrap=0, progress=False)
    assert summary["input_size"] == [544, 544] and summary["feature_map"] == [17, 17]
    table = (tmp_path / "f1" / "figure1.md").read_text()
    assert "feature map 17 x 17: N = 289" in table.splitlines()[0]


def test_figure1_verdict_reads_the_paired_intervals():
    from cov2pose.engine.studies.figure1 import verdict

    # individual intervals overlap; only the paired differences say whether the lead is beyond chance
    base = {f"{d}_spearman": v for d, v in [("log_euclidean", 0.28), ("cosine", 0.18), ("euclidean", 0.23)]}
    beyond = {
        "log_euclidean_minus_cosine_spearman_ci": [0.07, 0.12],
        "log_euclidean_minus_euclidean_spearman_ci": [0.02, 0.07],
    }
    within = {**beyond, "log_euclidean_minus_euclidean_spearman_ci": [-0.01, 0.09]}
    assert verdict({**base, **beyond}).startswith("holds:")
    assert verdict({**base, **within}).startswith("holds weakly")
    assert verdict(base).startswith("holds weakly")  # no bootstrap
    assert verdict({**base, "cosine_spearman": 0.30}).startswith("does not hold")


def test_ablate_command_names_an_unknown_variant_in_one_line(tmp_path, capsys):
    from cov2pose.cli import main

    assert (
        main(["ablate", "--config", "demo", "--variants", "full", "typo", "--out", str(tmp_path / "s")]) == 2
    )
    err = capsys.readouterr().err
    assert err.startswith("cov2pose ablate: --variants typo: unknown") and err.count("\n") == 1
    assert not (tmp_path / "s").exists()


@pytest.mark.parametrize("base", ["benchmark", "demo"])
def test_every_study_variant_is_a_valid_config_over_the_shipped_bases(base, tmp_path):
    """The benchmark weighs eq. 10's translation term (3): the variants whose loss has no such term (the
    log-tangent loss, the point loss) must reset it, not be refused."""
    from cov2pose.engine.config import load_config
    from cov2pose.engine.studies.ablation import study_configs

    cfg = load_config(base)
    for name, study in STUDIES.items():
        configs = study_configs(cfg, study, list(study.variants), [0], tmp_path / name)
        assert len(configs) == len(study.variants)
    assert load_config("benchmark").loss.translation_weight == 3.0
    no_term = study_configs(cfg, STUDIES["paper"], ["C_log_tangent_loss"], [0], tmp_path / "c")
    assert next(iter(no_term.values())).loss.translation_weight == 1.0


def test_the_second_stage_crops_around_the_first_stages_estimates(tmp_path):
    """The second stage on a first stage that estimated the true poses: every test target is boxed, one crop
    model per object is trained and evaluated, and its poses come back in the source images' ids."""
    from cov2pose.data.bop_io import load_scene
    from cov2pose.data.results import read_results_csv, write_results_csv
    from cov2pose.engine.studies.demo import BENCHMARK, demo_config, run_demo
    from cov2pose.engine.studies.second_stage import FIRST_RESULTS, run_second_stage, two_stage_metrics

    out, overrides = tmp_path / "bench", [*TINY_SYNTH, *TINY_MODEL, "data.objects=[1,4]"]
    run_demo(
        out, overrides=[*overrides, "demo.second_stage.enabled=false"], progress=False, pipeline=BENCHMARK
    )
    scene = load_scene(out / "data" / "test" / "000000")
    truth = [{"scene_id": 0, "im_id": i.im_id, "obj_id": i.obj_id, "R": i.R, "t": i.t}
             for i in scene.instances if i.obj_id in (1, 4)]  # fmt: skip
    write_results_csv(out / FIRST_RESULTS, truth)  # the first stage's estimates: the true poses
    cfg = demo_config(out, [], [*overrides, *SECOND_STAGE], False, BENCHMARK)
    second = run_second_stage(cfg, out, "benchmark", [*overrides, *SECOND_STAGE], False)
    assert set(second["per_object"]) == {"1", "4"} and "second stage obj 4" in second["timing_s"]
    boxes = json.loads((out / "second_stage" / "boxes.json").read_text())
    assert len(boxes) == len(truth) == 6 and second["boxes"].endswith("6 boxes for 6 estimates")
    crop_info = json.loads((out / "second_stage" / "obj_000004" / "crops" / "crop_info.json").read_text())
    assert crop_info["size"] == 48 and crop_info["box"]["test"].startswith("detections of")
    assert "jittered by up to 0.15" in crop_info["box"]["train_pbr"]
    assert all(s["count"] == 3 and s.get("targets_missed", 0) == 0 for s in second["per_object"].values())
    back = read_results_csv(out / "results.csv")
    assert sorted((r["obj_id"], r["im_id"]) for r in back) == sorted((r["obj_id"], r["im_id"]) for r in truth)
    first = {"mean": {"add(-s)": 100.0}, "per_object": {"1": {"add(-s)": 100.0}}, "dataset": "synthetic"}
    metrics = two_stage_metrics(cfg, out, first, second)  # the second stage's poses scored on the source
    assert (
        set(metrics["per_object"]) == {"1", "4"}
        and metrics["first_stage"]["per_object"] == first["per_object"]
    )
    for scores in metrics["per_object"].values():  # its poses' ADD(-S) errors scored against the truth
        assert scores["count"] == 3 and 0.0 <= scores["add(-s)"] <= 100.0 and "ar_mspd" in scores
    mean = np.mean([s["add(-s)"] for s in metrics["per_object"].values()])
    assert metrics["mean"]["add(-s)"] == pytest.approx(mean) and metrics["dataset"] == "synthetic"


def test_a_first_stage_that_boxes_no_target_scores_zero_in_the_second(tmp_path):
    """`benchmark` with demo.second_stage and an untrained first stage (its estimates behind the camera or
    off the images): no crop model is trained, each object scores 0 with its targets missed, and the
    report says so."""
    from cov2pose.engine.studies.demo import BENCHMARK, run_demo

    out = tmp_path / "bench"
    metrics = run_demo(
        out, overrides=[*TINY_SYNTH, *TINY_MODEL, *SECOND_STAGE], progress=False, pipeline=BENCHMARK
    )
    second = metrics["second_stage"]
    if json.loads((out / "second_stage" / "boxes.json").read_text()):
        pytest.skip("the untrained first stage boxed a target on this machine")
    assert second["per_object"] == {o: {"add(-s)": 0.0, "count": 0, "targets_missed": 3} for o in ("1", "4")}
    assert not (out / "second_stage" / "obj_000001" / "run").exists()
    assert (out / "results.csv").read_text().strip() == "scene_id,im_id,obj_id,score,R,t,time"
    assert (out / "results_first_stage.csv").read_text().count("\n") == 1 + 2 * 3  # the first stage's poses
    for obj in ("1", "4"):  # no estimate in results.csv: every target a miss, no error statistics
        scores = metrics["per_object"][obj]
        assert scores["add(-s)"] == 0.0 and scores["targets_missed"] == 3 and scores["ar_mssd"] == 0.0
        assert (
            "rotation_error_deg_mean" not in scores and "add(-s)" in metrics["first_stage"]["per_object"][obj]
        )
    report = (out / "report.md").read_text()
    assert "## Two stages: crops around the first stage's estimates" in report
    assert "| 1 | 0.0 | 0.0 | - | - | 0.0 | 3 |" in report and "second stage:" in report
