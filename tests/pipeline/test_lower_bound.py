"""The lower-bound stage's declaration and bookkeeping (posturemap.lower_bound).

The stage itself runs end to end in the quick reproduce test (tests/test_cli.py): one shift, a coarse mesh,
the mesh check, the ANN-feedback and dynamic-map conditions.  Here: the settings and their errors, the
config table, the percent-of-possible arithmetic and the refusal of ANN efforts run with other gains.
"""

import json

import pytest

from posturemap.infra.artifacts import atomic_write_json
from posturemap.pipeline.settings import ConfigError, load_config
from posturemap.pipeline.lower_bound import LowerBoundSettings, _ann_efforts, percent_of_possible
from posturemap.simulation.protocol import TARGETS


def test_settings_from_the_shipped_study():
    s = LowerBoundSettings.from_config(load_config("audu2014")["trajopt"])
    assert s.targets == TARGETS and s.intervals == 40 and s.endpoints == "least-effort" and s.suffix == ""
    s2 = LowerBoundSettings.from_config(load_config("audu2014", {"trajopt": {"targets": "forward, left",
                                                                             "endpoints": "posture-optimisation"}})["trajopt"])
    assert s2.targets == ("forward", "left") and s2.suffix == "_posture-optimisation"
    w = s.weights()
    assert (w.effort, w.excitation, w.acceleration, w.force_rate) == (1.0, 0.1, 1e-3, 1e-3)


@pytest.mark.parametrize("kw, msg", [({"intervals": 2}, "intervals"), ({"endpoints": "grid"}, "endpoints"),
                                     ({"check_max_iter": 0}, "check_max_iter"),
                                     ({"targets": ("up",)}, "targets"), ({"targets": ()}, "targets"),
                                     ({"refine_rounds": -1}, "refine_rounds"), ({"mesh_threshold": 0.0}, "mesh_threshold"),
                                     ({"max_intervals": 10}, "max_intervals"), ({"com_tracking": "x"}, "com_tracking"),
                                     ({"excitation_weight": -1.0}, "excitation")])
def test_bad_settings_are_named(kw, msg):
    with pytest.raises(ValueError, match=msg):
        LowerBoundSettings(**kw)


def test_bad_config_names_the_table():
    with pytest.raises(ConfigError, match=r"\[trajopt\].*targets"):
        load_config("audu2014", {"trajopt": {"targets": "sideways"}})
    with pytest.raises(ConfigError, match="trajopt.refine_rounds"):
        load_config("audu2014", {"trajopt": {"refine_rounds": 11}})


def test_percent_of_possible():
    efforts = {"ul_alone": {"forward": 30.0, "left": 10.0}, "posture_follower": {"forward": 20.0, "left": 12.0},
               "baseline": {"forward": 30.0}}
    p = percent_of_possible(efforts, {"forward": 10.0, "left": 10.0})
    assert p["posture_follower"]["forward"] == pytest.approx(50.0)
    assert p["ul_alone"]["forward"] == 0.0 and p["baseline"]["forward"] == 0.0
    assert p["posture_follower"]["left"] is None          # no possible reduction: undefined, not divided by zero
    assert p["baseline"]["left"] is None                  # not run


def test_ann_efforts_need_the_protocols_gains(tmp_path):
    row = {"ul_alone": 30.0, "ann_feedback": 28.0, "ann_feedback_no_deadband": 27.0}
    atomic_write_json(tmp_path / "seed000_posture_shift.json",
                      {"protocol_key": "abc", "effort_N": {"forward": row},
                       "tracking_rms_m": {"ann_feedback": {"forward": 0.01}}})
    notes = []
    eff, track = _ann_efforts(tmp_path, {"key": "abc"}, notes)
    assert eff["ann_feedback"] == {"forward": 28.0} and track["ann_feedback"] == {"forward": 0.01} and not notes
    eff, _ = _ann_efforts(tmp_path, {"key": "other"}, notes)
    assert eff == {} and "not comparable" in notes[0]
    eff, _ = _ann_efforts(tmp_path / "nowhere", {"key": "abc"}, notes)
    assert eff == {} and "missing" in notes[1]
    json.dumps(notes)
