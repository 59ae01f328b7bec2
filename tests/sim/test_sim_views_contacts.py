"""The camera view and the collision rule both simulators share (sats_sim.sensors)."""

from __future__ import annotations

import math

import pytest

from sats_sim.dynamics import CarState
from sats_sim.sensors import CAR_WIDTH_M, PLATE_MIN_GAP_M, Contacts, plate_view

LENGTH_M = 0.55


def test_the_plate_is_seen_from_the_bumper_with_its_relative_heading() -> None:
    me = CarState(0.0, 0.0, math.radians(10.0))
    ahead = CarState(0.0, 0.0, math.radians(350.0))
    view = plate_view(me, ahead, 2.0, 0.1, LENGTH_M)
    assert view is not None
    range_m, bearing_deg, relative_deg = view
    assert range_m == pytest.approx(1.45)  # bumper to bumper
    assert bearing_deg == pytest.approx(math.degrees(math.atan2(0.1, 1.45)))
    assert relative_deg == pytest.approx(-20.0)  # wrapped, not 340


def test_no_plate_without_a_car_ahead_or_nearer_than_a_whole_plate() -> None:
    me = CarState(0.0, 0.0, 0.0)
    assert plate_view(me, None, 2.0, 0.0, LENGTH_M) is None
    assert plate_view(me, me, LENGTH_M + PLATE_MIN_GAP_M - 1e-6, 0.0, LENGTH_M) is None
    assert plate_view(me, me, LENGTH_M + PLATE_MIN_GAP_M + 1e-6, 0.0, LENGTH_M) is not None
    assert plate_view(me, me, math.nan, math.nan, LENGTH_M) is None  # the leader's NaNs


def test_a_contact_counts_once_however_many_steps_it_lasts() -> None:
    contacts = Contacts(3)
    touching = [contacts.update(1, d, 0.0, LENGTH_M) for d in (0.7, 0.55, 0.5, 0.52, 0.6)]
    assert touching == [False, True, True, True, False]
    assert contacts.count == 1
    contacts.update(1, 0.5, 0.0, LENGTH_M)
    assert contacts.count == 2  # touching again: a second contact
    contacts.update(2, 0.5, 0.0, LENGTH_M)
    assert contacts.count == 3  # another car's contact is its own


def test_a_car_beside_the_one_ahead_or_past_it_is_no_collision() -> None:
    contacts = Contacts(2)
    assert not contacts.update(1, 0.3, CAR_WIDTH_M, LENGTH_M)  # abreast, a width apart
    assert not contacts.update(1, -2.0 * LENGTH_M + LENGTH_M, 0.0, LENGTH_M)  # two lengths on
    assert not contacts.update(1, math.nan, math.nan, LENGTH_M)
    assert contacts.count == 0
    assert contacts.update(1, 0.3, 0.9 * CAR_WIDTH_M, LENGTH_M)
    assert contacts.count == 1
