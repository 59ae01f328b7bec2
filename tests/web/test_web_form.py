"""The configuration form shows what the selected cars run (read from the cars), in Chromium.

Four real controllers and a real ``sats-station`` (the shared ``Fleet``). Another client (a
script on the station's WebSocket, as a second operator's page would be) pushes different
values to bb1 and bb2; the page, with both ticked, must show each car's value as the car's own
parameter service reports it, mark the fields where they differ, follow a further push from
that other client without a reload, show what a push of its own would change, and after it
the per-car result and the new values. Screenshot: test-artifacts/web-form.png.
"""

from __future__ import annotations

import json
import re
import urllib.error
import urllib.request
from typing import Any

import pytest
from station_fleet import ARTIFACTS, TOKEN, Fleet, open_station

pytestmark = pytest.mark.dds


def car_values(fleet: Fleet, car: str) -> dict[str, Any]:
    """Every controller parameter of ``car``, from its own parameter service."""
    from sats_car_ros.car_client import CarClient
    from sats_car_ros.params import SPECS

    names = [s.name for s in SPECS if not s.read_only]
    client = CarClient(fleet.side.node, car, watch=False)
    try:
        read = client.get_parameters(names, 10.0)
    finally:
        client.close()
    assert read.ok, read
    return read.values


def push(fleet: Fleet, config: dict[str, Any], cars: list[str]) -> None:
    _, result = fleet.ws([{"op": "push", "token": TOKEN, "config": config, "cars": cars}])
    assert {c: r["result"] for c, r in result["results"].items()} == dict.fromkeys(
        cars, "applied"
    ), result


def same(a: Any, b: Any) -> bool:
    if isinstance(a, float | int) and not isinstance(a, bool) and isinstance(b, float | int):
        return abs(a - b) <= 1e-9 * max(1.0, abs(a))
    return bool(a == b)


def shown(page: Any, name: str) -> dict[str, Any]:
    return json.loads(page.locator(f"#config .field[data-name='{name}']").get_attribute(
        "data-values") or "{}")  # fmt: skip


def test_form_values_are_the_cars_own_after_a_push_from_another_client(
    fleet: Fleet, page: Any
) -> None:
    from playwright.sync_api import expect

    push(fleet, {"kp": 1.3, "h": 0.7, "lookahead": 6.5}, ["bb1"])
    push(fleet, {"kp": 0.8, "h": 0.7, "d_amplitude": 0.2}, ["bb2"])
    open_station(page, fleet, TOKEN)
    page.check("#cars input.pick[data-car='bb1']")
    page.check("#cars input.pick[data-car='bb2']")
    expect(page.locator("#values-state")).to_contain_text("read from 2 of 2 cars", timeout=20_000)

    # Every parameter field: the value each car's parameter service gives, field by field.
    cars = {c: car_values(fleet, c) for c in ("bb1", "bb2")}
    fields = page.locator("#config .field[data-group='parameters']").evaluate_all(
        "(rows) => rows.map((r) => r.dataset.name)"
    )
    assert len(fields) > 30
    for name in fields:
        want = {c: cars[c][name] for c in cars}
        got = shown(page, name)
        assert got.keys() == want.keys(), name
        for car, value in want.items():
            assert same(got[car], value), (name, car, got, want)
        differs = page.locator(f"#config .field[data-name='{name}'].differs").count() == 1
        assert differs == (not same(want["bb1"], want["bb2"])), name
    assert cars["bb1"]["kp"] == pytest.approx(1.3) and cars["bb2"]["kp"] == pytest.approx(0.8)
    expect(page.locator("#config .field[data-name='kp'] .now")).to_have_text(
        "differs: bb1 1.3 · bb2 0.8"
    )
    expect(page.locator("#config .field[data-name='h'] .now")).to_have_text("now 0.7")
    assert page.input_value("#f-h") == "0.7"
    # The command: what this station last sent (bb1 got none, bb2 the 0.2 m/s disturbance).
    assert shown(page, "d_amplitude") == {"bb2": pytest.approx(0.2)}

    # Another client pushes again: the page follows without a reload, from the cars.
    push(fleet, {"kp": 1.9}, ["bb2"])
    expect(page.locator("#config .field[data-name='kp'] .now")).to_have_text(
        "differs: bb1 1.3 · bb2 1.9", timeout=20_000
    )
    assert car_values(fleet, "bb2")["kp"] == pytest.approx(1.9)

    # A change of our own: the value it replaces next to the new one, then the per-car result.
    page.fill("#f-kp", "1.1")
    expect(page.locator("#config .field[data-name='kp'] .now")).to_have_text(
        "differs: bb1 1.3 · bb2 1.9 → 1.1"
    )
    expect(page.locator("#config .field[data-name='kp']")).to_have_class(re.compile(r"\bchanges\b"))
    ARTIFACTS.mkdir(exist_ok=True)
    page.locator("#config-section").screenshot(path=str(ARTIFACTS / "web-form.png"))
    page.click("#apply")
    expect(page.locator("#push-message")).to_have_text("applied on 2 of 2 cars", timeout=60_000)
    results = page.locator("#results tbody tr").all_inner_texts()
    assert [r.split()[:2] for r in results] == [["bb1", "applied"], ["bb2", "applied"]]
    expect(page.locator("#config .field[data-name='kp'] .now")).to_have_text(
        "now 1.1", timeout=20_000
    )
    assert {c: car_values(fleet, c)["kp"] for c in ("bb1", "bb2")} == {
        "bb1": pytest.approx(1.1),
        "bb2": pytest.approx(1.1),
    }
    assert page.locator("#config .field[data-name='kp'].differs").count() == 0


def test_an_unreachable_car_is_named_and_the_others_still_read(fleet: Fleet) -> None:
    with urllib.request.urlopen(fleet.url + "api/cars?cars=bb1,nosuchcar", timeout=30) as r:
        body = json.load(r)
    assert "parameters" in body["cars"]["bb1"] and body["cars"]["bb1"]["parameters"]["kp"]
    assert body["cars"]["nosuchcar"]["error"] == "no parameter service"
    assert body["cars"]["nosuchcar"]["command"] is None
    try:
        urllib.request.urlopen(fleet.url + "api/cars?cars=bad%20name", timeout=10)
        raise AssertionError("a bad car name was accepted")
    except urllib.error.HTTPError as err:
        assert err.code == 400
