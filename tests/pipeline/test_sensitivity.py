"""posturemap.pipeline.sensitivity: the assumed elements of the seed-002 body varied one at a time, on a tiny grid
and 4.5-s runs; the default body's shifts taken from a current protocol stage; a rerun reuses the artifact."""

import pytest

from posturemap.config.subject import load_subject
from posturemap.infra.artifacts import read_verified_json
from posturemap.model.standing import human_model_hash
from posturemap.pipeline import sensitivity
from posturemap.pipeline.seed002 import run_protocol_stage
from posturemap.pipeline.sensitivity import ELEMENTS, run_sensitivity_stage, variant_subject
from posturemap.pipeline.stages import PostureStageConfig, run_posture_stages
from posturemap.posture.grid import GridSettings, GridSpec
from posturemap.simulation.protocol import ShiftTiming, spec_from_artifacts
from posturemap.simulation.simulator import SimulationConfig
from posturemap.simulation.upper_limb import UpperLimbGains
from posturemap.studies import sensitivity as study

TINY = PostureStageConfig(grid=GridSpec(0.0, 0.08, -0.04, 0.04, 0.04), settings=GridSettings(n_starts=2),
                          compare_degrees=(1, 2), activation_degree=2)
TIMING = ShiftTiming(1.5, 1.0, 0.5, 1.0, 0.5)


@pytest.fixture(scope="module")
def stage(tmp_path_factory):
    results = tmp_path_factory.mktemp("results")
    run_posture_stages(TINY, results, workers=1)
    out = results / "audu2014"
    spec = spec_from_artifacts(out, "audu2014", timing=TIMING,
                               config=SimulationConfig(duration=TIMING.duration, record_period=0.02, on_failure="stop"))
    gains = UpperLimbGains.paper()
    protocol = run_protocol_stage(out, gains, spec=spec, workers=1)
    summary = run_sensitivity_stage(out, gains, spec=spec, workers=1)
    return results, out, spec, gains, protocol, summary


@pytest.mark.slow      # the sensitivity stage fixture: about 2 min
def test_every_variant_changes_one_element_and_is_measured(stage):
    _, out, _, _, _, s = stage
    rows = {r["id"]: r for r in s["variants"]}
    from posturemap.muscles.stable_statics import REACH_DISTURBANCE_NM
    assert len(rows) == 17 and s["defaults"] == {"strength_scale": 0.5, "passive_scale": 1.0,
                                                "ankle_ligaments": "demers2017", "joint_damping": 5.0,
                                                "walker_hand_stiffness": 500.0, "contact": "surface",
                                                "coactivation_share": 1.0, "stability_tolerance_deg": 2.0,
                                                "stability_disturbance_Nm": REACH_DISTURBANCE_NM}
    for rid in ("stability_tolerance_deg=5", "stability_disturbance_Nm=0"):   # a lower margin: never stiffer
        st, default = rows[rid]["statics"], rows["default"]["statics"]
        assert st["stability_requirement"]["margin_Nm_per_rad"] < default["stability_requirement"]["margin_Nm_per_rad"]
        assert st["n_stable"] >= default["n_stable"]
    for e in s["elements"]:
        assert len(e["rows"]) == (2 if e["name"] in ("contact", "ankle_ligaments") else 3)
        assert e["rows"].count("default") == 1
        for v, rid in zip(e["values"], e["rows"]):
            r = rows[rid]
            assert r["changes"] == ({} if rid == "default" else {e["name"]: v})
            assert r["source_status"] == ("the subject's body (every element at its default)" if rid == "default"
                                          else e["source_status"])
            assert set(r["neutral"]) == {"ul_alone", "baseline", "posture_follower"}
            assert set(r["stability"]) == set(r["shifts"]) == {"baseline", "posture_follower"}
            for c, m in r["neutral"].items():
                assert m["failed"] or m["steady_effort_N"] > 0
            for c, sh in r["shifts"].items():
                assert set(sh["efforts_N"]) | set(sh["failed_targets"]) == set(s["targets"])
    for v in (0.3, 1.0):
        r = rows[f"strength_scale={v:g}"]
        assert r["statics"]["strength_scale"] == v == r["body"]["strength_scale"]
        assert load_subject(out / "sensitivity" / f"strength_scale_{v:g}" / "subject.toml").strength_scale == v
    for v in (0.5, 1.5):
        r = rows[f"passive_scale={v:g}"]
        assert r["statics"]["passive_scale"] == v == r["body"]["passive_scale"]
        assert read_verified_json(out / "sensitivity" / f"passive_scale_{v:g}" / "statics.json")["passive"][
            "settings"]["scale"] == v
    for v in (250.0, 1000.0):
        r = rows[f"walker_hand_stiffness={v:g}"]
        assert r["body"]["walker_stiffness_Nm_per_rad"] == pytest.approx(2 * v * 0.55 ** 2)
        assert r["statics"]["from"] == sensitivity.WALKER_STATICS
        assert {k: r["statics"][k] for k in ("n_holdable_strict", "n_holdable_lower_limb")} == \
               {k: rows["default"]["statics"][k] for k in ("n_holdable_strict", "n_holdable_lower_limb")}
    lig = rows["ankle_ligaments=none"]
    assert lig["body"]["ankle_ligaments"] == "none" and rows["default"]["body"]["ankle_ligaments"] == "demers2017"
    assert read_verified_json(out / "sensitivity" / "ankle_ligaments_none" / "statics.json")["passive"][
        "settings"]["ankle_ligaments"] == "none"
    for v in (2.5, 10.0):
        r = rows[f"joint_damping={v:g}"]
        assert r["body"]["joint_damping_Nms_per_rad"] == v and r["statics"]["from"] == sensitivity.DAMPING_STATICS
        assert r["statics"]["n_holdable_lower_limb"] == rows["default"]["statics"]["n_holdable_lower_limb"]
    legacy = rows["contact=legacy"]
    assert legacy["statics"]["contact"] == "legacy" == legacy["body"]["contact"]
    assert rows["default"]["statics"]["contact"] == "surface"
    assert read_verified_json(out / "sensitivity" / "contact_legacy" / "statics.json")["settings"]["contact"] == "legacy"
    half = rows["coactivation_share=0.5"]
    assert half["body"]["coactivation_share"] == 0.5 and rows["default"]["body"]["coactivation_share"] == 1.0
    ch = read_verified_json(out / "sensitivity" / "coactivation_share_0.5" / "statics.json")["channels"]
    assert ch["RMG"] == {"medgas_r": 1.0, "latgas_r": 0.5, "perlong_r": 0.5} and ch["RTA"]["pertert_r"] == 0.5
    none = read_verified_json(out / "sensitivity" / "coactivation_share_0" / "statics.json")
    assert none["channels"]["RMG"] == {"medgas_r": 1.0} and "perlong_r" not in none["muscles"]
    # the variants differ from the default body where they should: the stiffer walker stiffens the stance
    stiff = rows["walker_hand_stiffness=1000"]["stability"]["baseline"]["min_eigenvalue"]
    assert stiff > rows["walker_hand_stiffness=250"]["stability"]["baseline"]["min_eigenvalue"]


@pytest.mark.slow      # the sensitivity stage fixture: about 2 min
def test_stronger_muscles_hold_no_fewer_postures(stage):
    rows = {r["id"]: r for r in stage[-1]["variants"]}
    # at the muscle-driven (lower-limb) joints; the strict count may drop: the trunk has no stimulated flexor and
    # the passive forces scale with F0, so stronger muscles leave larger trunk reserves (measured on this grid:
    # 5.1 / 5.4 / 6.0 N m at its back corner), which the arms carry
    n = [rows[i]["statics"]["n_holdable_lower_limb"] for i in ("strength_scale=0.3", "default", "strength_scale=1")]
    assert n == sorted(n), n


@pytest.mark.slow      # the sensitivity stage fixture: about 2 min
def test_the_default_body_reuses_the_current_protocol_stage(stage):
    _, _, _, _, protocol, s = stage
    default = next(r for r in s["variants"] if r["id"] == "default")
    assert default["shifts_from"] == "protocol_summary.json"
    for c in ("baseline", "posture_follower"):
        assert default["shifts"][c]["efforts_N"] == protocol["efforts_N"][c]
    # neutral runs for all; shifts for all but the default: the left side and one right-side check run, and
    # the other right-side runs where the check disagreed
    failed = sum(not r["mirror"]["passed"] for r in s["variants"] if r["id"] != "default")
    assert s["n_runs"] == 17 * 3 + 16 * (2 * 3 + 1) + 3 * failed


@pytest.mark.slow      # the sensitivity stage fixture: about 2 min
def test_right_side_shifts_are_the_checked_mirror_images(stage):
    s = stage[-1]
    for r in s["variants"]:
        if r["id"] == "default":
            assert r["mirror"] is None
            continue
        m = r["mirror"]
        assert m["check"] == "baseline right vs left" and m["tolerance"] == 1e-3
        assert m["passed"] == (m["relative_difference"] <= 1e-3)
        b = r["shifts"]["baseline"]["efforts_N"]
        assert abs(b["right"] - b["left"]) / b["left"] == pytest.approx(m["relative_difference"])
        if not m["passed"]:          # (the tiny grid's maps are not exactly symmetric: most variants run all)
            assert m["mirrored_runs"] == []
            continue
        assert m["mirrored_runs"] == ["baseline right_diagonal", "posture_follower right",
                                      "posture_follower right_diagonal"]
        for c in ("baseline", "posture_follower"):
            e = r["shifts"][c]["efforts_N"]
            assert e["right_diagonal"] == e["left_diagonal"]
    assert any(r["mirror"] and r["mirror"]["passed"] for r in s["variants"])


def test_a_check_that_disagrees_runs_the_right_side():
    mirror = sensitivity.mirror_plan(("forward", "left", "left_diagonal", "right", "right_diagonal"))
    run = {"failed": False, "mean_effort_N": 10.0}
    done = {(c, t): run for c, t in sensitivity.shift_runs(mirror)}
    assert len(done) == 7 and sensitivity.mirror_shifts(mirror, done)["passed"]
    done["baseline", "right"] = {"failed": False, "mean_effort_N": 10.1}
    m = sensitivity.mirror_shifts(mirror, done)
    assert not m["passed"] and m["mirrored"] == {} and sorted(m["run"]) == [
        ("baseline", "right_diagonal"), ("posture_follower", "right"), ("posture_follower", "right_diagonal")]
    done["baseline", "right"] = {"failed": True, "mean_effort_N": float("nan")}
    assert not sensitivity.mirror_shifts(mirror, done)["passed"]
    assert len(sensitivity.shift_runs(None)) == 10


@pytest.mark.slow      # the sensitivity stage fixture: about 2 min
def test_a_rerun_reuses_the_artifact_and_the_study_writes_its_table(stage, monkeypatch):
    results, out, spec, gains, _, s = stage
    before = (out / "sensitivity.json").read_bytes()

    def no_runs(*a, **k):
        raise AssertionError("a cached sensitivity stage ran simulations")
    monkeypatch.setattr(sensitivity, "make_executor", no_runs)
    assert run_sensitivity_stage(out, gains, spec=spec, workers=1) == s
    assert (out / "sensitivity.json").read_bytes() == before
    with pytest.raises(AssertionError, match="ran simulations"):       # other gains: another key, recomputed
        run_sensitivity_stage(out, UpperLimbGains(gains.KP * 1.1, gains.KD), spec=spec, workers=1)
    md, csv = study.main(results, out)
    text = md.read_text()
    assert md == results / "comparisons" / "sensitivity.md" and text.count("| strength_scale |") == 3
    assert "What the numbers say" in text and len(csv.read_text().splitlines()) == 1 + 25
    assert text.count("| stability_tolerance_deg |") == 3 and text.count("| stability_disturbance_Nm |") == 3
    assert text.count("| contact |") == 2 and "| contact | legacy |" in text
    assert text.count("| joint_damping |") == 3 and "| ankle_ligaments | none |" in text


def test_variant_subject_is_the_same_body_with_another_strength(tmp_path):
    path = variant_subject("audu2014", 0.8, tmp_path)
    assert load_subject(path).strength_scale == 0.8 and human_model_hash(path) == human_model_hash("audu2014")
    (tmp_path / "no_strength.toml").write_text('[subject]\nname = "x"\nheight = 1.7\nmass = 70.0\n')
    with pytest.raises(ValueError, match="strength_scale"):
        variant_subject(str(tmp_path / "no_strength.toml"), 0.8, tmp_path / "v")
    assert [e.name for e in ELEMENTS] == ["strength_scale", "passive_scale", "ankle_ligaments", "joint_damping",
                                          "walker_hand_stiffness", "contact", "stability_tolerance_deg",
                                          "stability_disturbance_Nm", "coactivation_share"]


def test_variant_channels_change_the_co_activated_shares_only(tmp_path):
    from posturemap.pipeline.sensitivity import coactivation_share, variant_channels
    assert coactivation_share("audu2014") == 1.0
    path = variant_channels("audu2014", 0.3, tmp_path)
    chans = {c["name"]: dict(c["muscles"]) for c in load_subject(path).channels}
    assert chans["LMG"] == {"medgas_l": 1.0, "latgas_l": 0.3, "perlong_l": 0.3} and chans["RVL"] == {"vaslat_r": 1.0}
    assert coactivation_share(path) == 0.3 and human_model_hash(path) == human_model_hash("audu2014")
    off = variant_channels("audu2014", 0.0, tmp_path / "off")
    assert {c["name"]: dict(c["muscles"]) for c in load_subject(off).channels}["RTA"] == {"tibant_r": 1.0}
    assert coactivation_share(off) is None
