"""The CoM-acceleration feedback controller (seed 000, Figure 1)."""

import numpy as np
import pytest

from posturemap.control.base import constant_stimulation
from posturemap.feedback.controller import (SEED_EXTERNAL_GAINS, SEED_INTERNAL_GAINS, AccelerationFeedback,
                                            DirectionalGains, channel_contributions)
from posturemap.feedback.accel_map import directional_maximum, map_maxima_from_polygon
from posturemap.stimulation.channels import channel_table
from posturemap.control.base import Controller, Observation
from posturemap.stimulation import Stimulator


def obs(acc, t=0.0):
    return Observation(t=t, com=np.array([0.07, 0.0, 1.0]), com_acceleration=np.array([acc[0], acc[1], 0.0]))


def test_gains():
    assert SEED_EXTERNAL_GAINS.scaled(0.6, 1.6).front == pytest.approx(SEED_INTERNAL_GAINS.front)
    assert SEED_EXTERNAL_GAINS.scaled(0.6, 1.6).right == pytest.approx(SEED_INTERNAL_GAINS.right)
    with pytest.raises(ValueError):
        DirectionalGains(1, -1, 1, 1)


def test_polygon_maxima_match_the_lp(net_and_problem):
    net, p = net_and_problem
    m = map_maxima_from_polygon(net.polygon)
    for d in ("front", "back", "left", "right"):
        assert m[d] == pytest.approx(directional_maximum(p, d), rel=1e-9)


def test_deadband_gives_the_standing_minimum(setup, net_and_problem):
    net, _ = net_and_problem
    c = AccelerationFeedback(net, setup.table, setup.muscles.names)
    assert isinstance(c, Controller) and c.update_period == pytest.approx(0.05)
    small = (0.14 * c.maxima["front"], -0.14 * c.maxima["right"])
    assert c.after_deadband(*small) == (0.0, 0.0)
    u = c.update(obs(small))
    base = constant_stimulation(setup.table, setup.muscles.names).update(obs(small))
    assert np.allclose(u, base)
    assert np.allclose(c.last["pulse_widths_us"], setup.table.pw_min)


def test_negative_directional_gains(setup, net_and_problem):
    net, _ = net_and_problem
    g = DirectionalGains(front=0.5, back=1.0, left=2.0, right=0.25)
    c = AccelerationFeedback(net, setup.table, setup.muscles.names, gains=g)
    big_fwd = 0.5 * c.maxima["front"]
    assert c.target(big_fwd, 0.0) == pytest.approx((-0.5 * big_fwd, 0.0))
    assert c.target(-0.4, 0.0) == pytest.approx((0.4, 0.0))
    big_left = 0.5 * c.maxima["left"]
    assert c.target(0.0, big_left) == pytest.approx((0.0, -2.0 * big_left))
    assert c.target(0.0, -0.5) == pytest.approx((0.0, 0.125))


def test_output_drives_the_map_channels_only(setup, net_and_problem):
    net, p = net_and_problem
    c = AccelerationFeedback(net, setup.table, setup.muscles.names, log=True)
    # the body accelerates backward: the controller asks for a forward acceleration
    u = c.update(obs((-0.5 * c.maxima["back"], 0.0)))
    assert u.shape == (len(setup.muscles.names),) and np.all((u >= 0) & (u <= 1))
    w, pw = c.last["W"], c.last["pulse_widths_us"]
    off = [i for i, n in enumerate(setup.table.names) if n not in net.output_names]
    assert np.all(w[off] == 0) and np.allclose(pw[off], setup.table.pw_min[off])
    assert w.max() > 0.05
    # the stimulation it picks accelerates the CoM forward (the map's linear model)
    on = [setup.table.names.index(n) for n in p.names]
    assert p.a_ap @ w[on] > 0
    assert len(c.log) == 1
    c.reset()
    assert c.log == []


def test_demands_beyond_the_map_are_clamped(setup, net_and_problem):
    net, _ = net_and_problem
    c = AccelerationFeedback(net, setup.table, setup.muscles.names, gains=DirectionalGains(50, 50, 50, 50))
    w = c.normalised_stimulation(-5.0, 3.0)
    assert np.all((w >= 0) & (w <= 1))


def test_through_the_stimulator_safety_layer(setup, net_and_problem):
    net, _ = net_and_problem
    stim = Stimulator(setup.table, rate_limit_us_per_frame=10.0)
    c = AccelerationFeedback(net, setup.table, setup.muscles.names, stimulator=stim)
    c.update(obs((-0.6 * c.maxima["back"], 0.0), t=0.0))
    assert np.max(c.last["pulse_widths_us"] - setup.table.pw_min) <= 10.0 + 1e-9


def test_needs_an_acceleration(setup, net_and_problem):
    net, _ = net_and_problem
    c = AccelerationFeedback(net, setup.table, setup.muscles.names)
    with pytest.raises(ValueError):
        c.update(Observation(t=0.0, com=np.zeros(3)))
    est = AccelerationFeedback(net, setup.table, setup.muscles.names, estimator=lambda o: (0.0, 0.0))
    assert est.update(Observation(t=0.0, com=np.zeros(3))).shape == (len(setup.muscles.names),)


def test_network_for_unknown_channels_is_refused(setup, net_and_problem):
    net, _ = net_and_problem
    small = channel_table([e for e in setup.model.subject.channels if e["name"] not in ("RME", "LME")])
    with pytest.raises(ValueError, match="not channels"):
        AccelerationFeedback(net, small, setup.muscles.names)


def test_contributions():
    c = channel_contributions([0.2, 0.0, 0.4], [1.0, 5.0, 0.5])
    assert c == pytest.approx([0.5, 0.0, 0.5])
    assert channel_contributions([0, 0], [1, 1]).sum() == 0

