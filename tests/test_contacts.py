"""Contact classification of simulated studies and ASC2D's frontal guarantee (issue 19)."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import assistme_study as am
from assistme_study.control import ASC, ASC2D, SensorLayout, certify_boundary, chair_plant
from assistme_study.control.twod import distance_to_go
from assistme_study.sim.contacts import (
    CONTACT_KINDS,
    classify_contact,
    contact_kind_table,
)
from assistme_study.sim.engine import Chair

CHAIR = Chair()  # front 0.75 m ahead of the axle, half width 0.325 m, sensors at -45/0/45 deg


@pytest.mark.parametrize(("pose", "rect", "approach", "kind"), [
    # a wall across the path, 1 cm ahead of the front edge, seen on the approach
    ((0.0, 0.0, 0.0), (0.76, -1.0, 1.0, 1.0), (-0.5, 0.0, 0.0), "frontal, sensed"),
    # a thin post at the front edge between the centre cone and the left sensor's cone
    ((0.0, 0.0, 0.0), (0.76, 0.24, 0.80, 0.26), (-0.15, 0.0, 0.0),
     "outside every sensor cone"),
    # a box beside the chair, met by its left side
    ((0.0, 0.0, 0.0), (-0.2, 0.33, 0.2, 0.6), None, "lateral"),
    # a box met by the front-right corner
    ((0.0, 0.0, 0.0), (0.755, -0.6, 1.0, -0.33), None, "at a corner"),
    # backing into a wall: no sensor looks backwards
    ((0.0, 0.0, 0.0), (-1.0, -1.0, -0.31, 1.0), None, "outside every sensor cone"),
    # the same wall ahead, the chair turned by 90 degrees (frame handling)
    ((0.0, 0.0, math.pi / 2), (-1.0, 0.76, 1.0, 1.0), (0.0, -0.5, math.pi / 2),
     "frontal, sensed"),
])
def test_contact_kinds_by_geometry(pose, rect, approach, kind):
    assert classify_contact(pose, rect, CHAIR, approach_pose=approach) == kind


def test_every_contact_of_a_study_is_classified(tmp_path):
    from sim_fixtures import tiny_circuit

    res = am.simulate_study(3, seed=5, pool="impaired", circuit=str(tiny_circuit(tmp_path)))
    c = res.contacts
    assert len(c) > 0 and set(c["kind"]) <= set(CONTACT_KINDS)
    tab = contact_kind_table(c)
    assert tab["contacts"].sum() == len(c)
    for _, g in tab.groupby("condition"):
        assert g["share"].sum() == pytest.approx(1.0)


@settings(max_examples=60, deadline=None)
@given(d=st.floats(0.05, 2.5))
def test_property_asc2d_distance_to_go_is_at_most_the_frontal_distance(d):
    # a wall perpendicular to the heading, d ahead of the sensors (all on the front edge): the
    # axis sensor reads d, the others the nearest point of their cones; the 2-D distance to go
    # never exceeds d (the condition under which the 1-D certificate carries over)
    layout = SensorLayout()
    half = math.radians(layout.beam_deg) / 2
    readings = []
    for a in np.deg2rad(layout.angles_deg):
        near = max(abs(a) - half, 0.0)  # the cone's ray closest to the wall's normal
        readings.append(d / math.cos(near))
    s = float(distance_to_go(np.array([readings]), layout)[0])
    assert s <= d + 1e-12


def test_asc2d_keeps_the_certificate_for_a_frontal_wall():
    # straight at a wall at full stick, the three front sensors' readings of it, the certified
    # ASC through ASC2D: no contact above the limit (ideal sensors; 10 Hz, latency 0.1 s)
    cb = certify_boundary()
    ctrl = ASC2D(ASC(cb))
    plant = chair_plant()
    half = math.radians(ctrl.layout.beam_deg) / 2
    from assistme_study.control import RangeHold

    hold = RangeHold(3)
    s, v, pending, worst = 2.5, 0.0, 0.0, 0.0
    for _ in range(400):
        reads = hold.update([s / math.cos(max(abs(a) - half, 0.0))
                             for a in np.deg2rad(ctrl.layout.angles_deg)])
        u = float(ctrl.command_many(reads[None, :], v, 0.536448, 0.0)[0][0])
        s = max(0.0, s - v * plant.dt)
        v, pending = plant.sigma1 * v + plant.sigma2 * min(pending, plant.v_hi), u
        if s == 0.0:
            worst = max(worst, v)
    assert worst <= cb.contact_limit
    assert 0.0 < s < 0.3  # it came close and stopped
