"""The web console in a real headless chromium against a real `hexapod serve` on the simulator (docs/console.md).

What a person at the page would check: it loads with no errors and asks nothing of the internet, it shows the
mode, its buttons and jog keys move the robot (seen in GET /v1/state, not in the page), a refusal and a fault
are shown with their messages, it fits a phone, and with tokens configured it asks for one once.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any
from urllib.parse import urlsplit

from tests.console.conftest import Browser, Daemon, running_daemon


def _open(browser_factory: Any, daemon: Daemon, **kwargs: Any) -> Browser:
    browser: Browser = browser_factory(**kwargs)
    browser.page.goto(daemon.url + "/")
    return browser


def _drawn(browser: Browser) -> None:
    browser.page.wait_for_selector('#scene[data-drawn="true"]')


def _mode(browser: Browser, mode: str) -> None:
    browser.page.wait_for_function("m => document.getElementById('mode').textContent === m", arg=mode)


def test_the_page_loads_clean_draws_the_robot_and_asks_nothing_beyond_loopback(
    browser_factory: Any, idle: Daemon, tmp_path: Path
) -> None:
    browser = _open(browser_factory, idle)
    _drawn(browser)
    _mode(browser, "disabled")
    page = browser.page
    # The stream feeds the page: the readout follows the measured pose, and the plots have points.
    page.wait_for_function("document.getElementById('stream-status').textContent === 'live'")
    z = float(page.inner_text("#pose-measured td:nth-child(4)"))
    assert abs(z - idle.state()["measured"]["pose"]["z"]) < 1.0
    page.wait_for_timeout(1500)  # a second and a half of plot, for the picture
    shot = tmp_path / "console.png"
    page.screenshot(path=str(shot), full_page=True)
    print(f"screenshot of the console: {shot}")
    assert shot.stat().st_size > 10_000
    assert browser.unexpected_errors() == [] and browser.errors == []
    hosts = {urlsplit(url).netloc for url in browser.requests}
    assert hosts == {urlsplit(idle.url).netloc}, browser.requests
    assert any(url.endswith("/v1/stream") for url in browser.requests)


def test_enable_then_the_jog_keys_move_the_measured_pose(browser_factory: Any, idle: Daemon) -> None:
    browser = _open(browser_factory, idle)
    _drawn(browser)
    browser.page.click("#enable")
    idle.wait(lambda s: s["mode"] == "enabled", "enabled after the click")
    _mode(browser, "enabled")
    z0 = idle.state()["measured"]["pose"]["z"]
    browser.page.select_option("#jog-step", "1")
    browser.page.focus("#scene")
    for _ in range(3):  # E is z +; the page sends at most one jog per 100 ms
        browser.page.keyboard.press("e")
        browser.page.wait_for_timeout(150)
    state = idle.wait(lambda s: s["measured"]["pose"]["z"] > z0 + 2.5 and s["mode"] == "enabled",
                      "the measured z 3 mm up after three jogs")
    assert abs(state["measured"]["pose"]["x"]) < 0.5  # z alone
    x0 = state["measured"]["pose"]["x"]
    browser.page.click("button[aria-label^='jog x minus']")
    idle.wait(lambda s: s["measured"]["pose"]["x"] < x0 - 0.7, "x 1 mm down after the minus button")
    browser.page.click("#disable")
    idle.wait(lambda s: s["mode"] == "disabled", "disabled after the click")
    assert browser.unexpected_errors() == []


def test_an_unreachable_goal_shows_the_daemons_refusal_inline(browser_factory: Any, idle: Daemon) -> None:
    browser = _open(browser_factory, idle)
    _drawn(browser)
    page = browser.page
    page.click("#enable")
    _mode(browser, "enabled")
    page.fill("#goal input[name=x]", "80")
    with page.expect_response(lambda r: r.url.endswith("/v1/goal")) as answer:
        page.click("#goal button[type=submit]")
    assert answer.value.status == 422
    detail = answer.value.json()["detail"]
    refusal = page.wait_for_selector("#goal-refusal:not([hidden])")
    text = refusal.inner_text()
    assert detail["error"] == "unreachable" and "unreachable" in text and "% of the path" in text, text
    # The daemon's reasons, one per arm, and the arms, as it gave them.
    assert detail["reasons"] and all(reason in text for reason in detail["reasons"]), text
    assert f"arms {', '.join(map(str, detail['arms']))}" in text
    assert "refused" in page.inner_text("#events")
    assert idle.state()["mode"] == "enabled"  # refused: nothing moved
    assert browser.unexpected_errors() == []


def test_a_fault_shows_its_message_and_reset_clears_it(browser_factory: Any, idle: Daemon) -> None:
    browser = _open(browser_factory, idle)
    _drawn(browser)
    page = browser.page
    page.click("#enable")
    idle.wait(lambda s: s["mode"] == "enabled", "enabled")
    idle.faults.stall(0)  # drive 0 jammed: it stops following its SETPOINTs
    home = idle.state()["commanded"]["pose"]
    status, _ = idle.request("POST", "/v1/goal", {"pose": {**home, "z": home["z"] + 12}, "duration": 1.0})
    assert status == 202
    banner = page.wait_for_selector("#fault:not([hidden])")
    fault = idle.wait(lambda s: s["fault"] is not None, "the tracking-error fault")["fault"]
    assert fault["code"] in banner.inner_text() and fault["message"] in banner.inner_text()
    _mode(browser, "fault")
    assert "fault" in page.inner_text("#events")
    idle.faults.unstall(0)
    page.click("#fault-reset")
    idle.wait(lambda s: s["mode"] == "disabled" and s["fault"] is None, "disabled with no fault after reset")
    page.wait_for_selector("#fault", state="hidden")
    _mode(browser, "disabled")
    assert browser.unexpected_errors() == []


def test_a_phone_in_the_dark_gets_one_column_and_every_control(browser_factory: Any, idle: Daemon,
                                                                tmp_path: Path) -> None:
    browser = _open(browser_factory, idle, width=390, height=844, dark=True)
    _drawn(browser)
    page = browser.page
    assert page.evaluate("document.documentElement.scrollWidth <= window.innerWidth + 1"), "sideways scrolling"
    view, controls = page.locator(".view").bounding_box(), page.locator(".controls").bounding_box()
    assert view is not None and controls is not None and controls["y"] >= view["y"] + view["height"]  # stacked
    background = page.evaluate("getComputedStyle(document.body).backgroundColor")
    assert background == "rgb(13, 17, 23)", background  # the dark palette
    # Keyboard only: Tab reaches the enable button, and Enter presses it.
    for _ in range(40):
        page.keyboard.press("Tab")
        if page.evaluate("document.activeElement.id") == "enable":
            break
    assert page.evaluate("document.activeElement.id") == "enable"
    assert page.evaluate("getComputedStyle(document.activeElement).outlineStyle") != "none"  # focus visible
    page.keyboard.press("Enter")
    idle.wait(lambda s: s["mode"] == "enabled", "enabled from the keyboard")
    shot = tmp_path / "console-phone.png"
    page.screenshot(path=str(shot), full_page=True)
    print(f"screenshot of the console on a phone: {shot}")
    assert browser.unexpected_errors() == []


def test_with_tokens_the_page_asks_once_and_then_works(browser_factory: Any, tmp_path: Path) -> None:
    observe, command = "console-observe-token", "console-command-token"
    tokens = f'[http]\ntoken = "{command}"\nobserve_token = "{observe}"\n'
    with running_daemon(tmp_path, extra_config=tokens, token=command) as daemon:
        browser = _open(browser_factory, daemon)
        page = browser.page
        page.wait_for_selector("#token-dialog[open]")
        page.fill("#token-input", observe)
        page.click("#token-form button[type=submit]")
        _drawn(browser)
        page.wait_for_function("document.getElementById('stream-status').textContent === 'live'")
        _mode(browser, "disabled")
        assert page.evaluate("sessionStorage.getItem('hexapod.token')") == observe
        assert page.evaluate("localStorage.length") == 0
        # The observe token only watches: enable is refused, with what to do about it.
        page.click("#enable")
        refusal = page.wait_for_selector("#command-refusal:not([hidden])")
        assert "forbidden" in refusal.inner_text() and "command token" in refusal.inner_text()
        assert daemon.state()["mode"] == "disabled"
        page.click("#token-button")
        page.fill("#token-input", command)
        page.click("#token-form button[type=submit]")
        page.click("#enable")
        daemon.wait(lambda s: s["mode"] == "enabled", "enabled with the command token")
        _mode(browser, "enabled")
        page.reload()  # the same tab: the token is still there, no prompt
        _drawn(browser)
        assert page.evaluate("document.getElementById('token-dialog').open") is False
        daemon.request("POST", "/v1/disable")
        assert browser.unexpected_errors() == []
