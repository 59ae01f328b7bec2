"""The page on a phone (390 px wide) and in high contrast, in Chromium with touch.

Four real controllers and a real ``sats-station`` (the shared ``Fleet``). At 390 x 844 CSS
pixels (a phone, touch, 2x pixels) nothing is wider than the screen, the e-stop is in view
and full width at the top of the page and after scrolling to the bottom, and one tap on it
stops every driving car (both PWM channels neutral) with both paths reported. The Contrast
button gives black on white, kept after a reload. Screenshots: test-artifacts/web-narrow.png,
web-narrow-bottom.png, web-contrast.png.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import pytest
from station_fleet import ARTIFACTS, STOP_DEADLINE_S, TOKEN, Fleet, open_station

from helpers.ros import wait_for

pytestmark = pytest.mark.dds

WIDTH, HEIGHT = 390, 844


@pytest.fixture
def phone(browser: Any) -> Iterator[Any]:
    context = browser.new_context(
        viewport={"width": WIDTH, "height": HEIGHT},
        device_scale_factor=2,
        is_mobile=True,
        has_touch=True,
    )
    page = context.new_page()
    errors: list[str] = []
    page.on("pageerror", lambda err: errors.append(str(err)))
    page.set_default_timeout(30_000)
    try:
        yield page
    finally:
        context.close()
    assert errors == [], errors


def in_view(page: Any, selector: str) -> dict[str, float]:
    box = page.locator(selector).bounding_box()
    assert box is not None, selector
    assert box["y"] >= 0 and box["y"] + box["height"] <= HEIGHT, box
    assert box["x"] >= 0 and box["x"] + box["width"] <= WIDTH, box
    return box


def test_a_phone_has_the_estop_in_reach_everywhere(fleet: Fleet, phone: Any) -> None:
    from playwright.sync_api import expect

    open_station(phone, fleet, TOKEN)
    phone.wait_for_function("() => window.satsStation.state.statusCount > 3")
    width = phone.evaluate("document.documentElement.scrollWidth")
    assert width <= WIDTH, f"the page is {width} px wide on a {WIDTH} px screen"
    box = in_view(phone, "#estop")
    assert box["width"] >= WIDTH - 40 and box["height"] >= 60, box  # a thumb finds it
    ARTIFACTS.mkdir(exist_ok=True)
    phone.screenshot(path=str(ARTIFACTS / "web-narrow.png"))
    # Every section is reached by scrolling down, the e-stop stays where it is.
    phone.evaluate("window.scrollTo(0, document.body.scrollHeight)")
    phone.wait_for_timeout(300)
    assert phone.evaluate("window.scrollY") > HEIGHT
    in_view(phone, "#estop")
    assert phone.evaluate("document.documentElement.scrollWidth") <= WIDTH
    phone.screenshot(path=str(ARTIFACTS / "web-narrow-bottom.png"))
    # Each car is a card: the state and its label in view of one another, no column cut off.
    card = phone.locator("#cars tbody tr[data-car='bb1']").bounding_box()
    assert card is not None and card["width"] <= WIDTH

    fleet.drive_and_arm()
    phone.tap("#estop")
    assert wait_for(fleet.all_neutral, STOP_DEADLINE_S), fleet.pwm_state()
    expect(phone.locator("#estop-http")).to_have_text("HTTP: got through", timeout=10_000)
    expect(phone.locator("#estop-ws")).to_have_text("WebSocket: got through", timeout=10_000)
    in_view(phone, "#estop-report")


def test_high_contrast_is_black_on_white_and_kept(fleet: Fleet, phone: Any) -> None:
    open_station(phone, fleet, TOKEN)
    normal = phone.evaluate("getComputedStyle(document.querySelector('section')).color")
    phone.click("#contrast")
    assert phone.evaluate("document.documentElement.classList.contains('contrast')")
    assert phone.get_attribute("#contrast", "aria-pressed") == "true"
    ink = phone.evaluate("getComputedStyle(document.querySelector('section')).color")
    assert ink == "rgb(0, 0, 0)" != normal
    assert phone.evaluate("getComputedStyle(document.body).backgroundColor") == "rgb(255, 255, 255)"
    phone.reload()
    phone.wait_for_selector("#cars tbody tr[data-car='bb1']")
    assert phone.evaluate("document.documentElement.classList.contains('contrast')")
    phone.screenshot(path=str(ARTIFACTS / "web-contrast.png"))
    in_view(phone, "#estop")
    phone.click("#contrast")
    assert not phone.evaluate("document.documentElement.classList.contains('contrast')")
