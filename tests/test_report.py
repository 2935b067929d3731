"""The HTML report (``oscadapt report``, ``reproduce --report``, ``sweep --report``): its
structure parsed without a browser (everywhere), then the page in headless Chromium (where
Debian's ``chromium`` and ``chromium-driver`` are installed: .ci/run installs them).

One page is built per test session (three experiments and a sweep) and shared by the tests.
The browser tests print where they keep their screenshots; with ``OSCADAPT_SCREENSHOTS=DIR``
they keep them in DIR (how docs/figures/report-*.png are made).
"""

from __future__ import annotations

import json
import os
import re
import shutil
import warnings
from html.parser import HTMLParser
from pathlib import Path

import numpy as np
import pytest

import oscadapt as oa
from oscadapt.claims import check_claims
from oscadapt.cli import main
from oscadapt.output import prepare_output_dir
from oscadapt.report import CSP, MAX_EVENTS_SHOWN, MAX_POINTS, Section, SweepSection, write_report
from oscadapt.reproduce import reproduce, run_scenario
from oscadapt.sim.trajectory import EventLog, Trajectory

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
#: input-relay: four runs, one diverging, 7000+ switching events; mimo-theorem1: V(t) of the
#: Lyapunov monitor; the sweep: two grid axes (heat maps).
SCENARIOS = ("input-relay", str(EXAMPLES / "mimo-theorem1.toml"))


def _busy_run() -> tuple[oa.Scenario, dict]:
    """A run of 100 000 switching events (made here: no scenario switches that often)."""
    sc = oa.load_scenario("deadzone-stiffness")
    t = np.linspace(0.0, 1.0, 20_001)
    log = np.column_stack([np.linspace(0, 1, 100_000), np.zeros(100_000), np.arange(100_000) % 2,
                           (np.arange(100_000) + 1) % 2])
    traj = Trajectory(t, {"r": np.sin(40 * t), "rdot": 40 * np.cos(40 * t), "x1": np.sin(40 * t),
                          "x2": np.cos(40 * t), "K1": -t, "K2": -2 * t, "phi": t, "u": np.cos(t)},
                      diagnostics={"steps": 123, "nfev": 456, "events": 100_000},
                      events=EventLog(log, ("gate",)), t_stop=1.0, name="busy")
    return sc, {"main": traj}


@pytest.fixture(scope="session")
def page(tmp_path_factory) -> Path:
    """The report of SCENARIOS, a run with 100 000 events and a sweep: DIR/index.html."""
    sections = []
    for sid in SCENARIOS:
        sc = oa.load_scenario(sid)
        runs = run_scenario(sc, "fast")
        sections.append(Section.of(sc, runs, check_claims(sc, runs), 1.0))
    sc, runs = _busy_run()
    sections.append(Section(f"{sc.id}-busy", "a run with 100000 events", Section.of(sc, runs, [], 0.0).figure,
                            [], Section.of(sc, runs, [], 0.0).runs, 0.0))
    ds = oa.sweep("deadzone-stiffness", values={"controller.lambda3": [1.0, 3.0, 10.0]},
                  grid={"controller.p": "0.5:4:4"})
    out = tmp_path_factory.mktemp("report")
    return write_report(prepare_output_dir(out), sections, [SweepSection.of(ds)],
                        command="oscadapt report --out DIR input-relay mimo-theorem1.toml")


class _Page(HTMLParser):
    """Tags with their attributes, the text of each table row, and the scripts."""

    def __init__(self):
        super().__init__()
        self.tags: list[tuple[str, dict]] = []
        self.scripts: list[tuple[dict, str]] = []
        self._script = None
        self.rows: list[tuple[dict, str]] = []
        self._row = None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        self.tags.append((tag, attrs))
        if tag == "script":
            self._script = (attrs, [])
        if tag == "tr":
            self._row = (attrs, [])

    def handle_endtag(self, tag):
        if tag == "script" and self._script:
            self.scripts.append((self._script[0], "".join(self._script[1])))
            self._script = None
        if tag == "tr" and self._row:
            self.rows.append((self._row[0], " ".join(self._row[1])))
            self._row = None

    def handle_data(self, data):
        if self._script:
            self._script[1].append(data)
        if self._row:
            self._row[1].append(data.strip())


@pytest.fixture(scope="session")
def parsed(page) -> _Page:
    p = _Page()
    p.feed(page.read_text(encoding="utf-8"))
    return p


def _sections(parsed) -> list[dict]:
    return [a for t, a in parsed.tags if t == "section"]


# -- the structure, without a browser --------------------------------------------------------
def test_page_is_self_contained(parsed, page):
    metas = [a for t, a in parsed.tags if t == "meta" and a.get("http-equiv") == "Content-Security-Policy"]
    assert metas and metas[0]["content"] == CSP and "default-src 'none'" in CSP
    for tag, attrs in parsed.tags:  # nothing is loaded from anywhere
        for key in ("src", "href"):
            value = attrs.get(key)
            assert value is None or value.startswith("#") or not re.match(r"[a-z]+:|//", value), (tag, attrs)
        assert tag not in ("link", "iframe", "object", "embed"), tag
    plotly = [s for a, s in parsed.scripts if "Plotly" in s and len(s) > 1_000_000]
    assert len(plotly) == 1  # plotly.js inlined once
    assert page.parent.joinpath(".oscadapt-output").read_text().splitlines()[1:] == ["index.html"]


def test_every_section_has_its_figure_claims_diagnostics_and_events(parsed):
    data = json.loads(next(s for a, s in parsed.scripts if a.get("id") == "report-data"))
    sections = _sections(parsed)
    assert [s["id"] for s in sections] == ["input-relay", "mimo-theorem1", "deadzone-stiffness-busy",
                                           "sweep-deadzone-stiffness"]
    figures = [a for t, a in parsed.tags if t == "div" and "figure" in a.get("class", "").split()]
    assert len(figures) == len(sections) == len(data["figures"])
    for fig in data["figures"]:
        assert fig["data"] and all(len(tr.get("x") or tr.get("z")) > 0 for tr in fig["data"])
        for tr in fig["data"]:
            if tr["type"] == "scatter":
                assert len(tr["x"]) == len(tr["y"]) <= MAX_POINTS + 2
    claims = [a for a, _ in parsed.rows if "claim" in a.get("class", "").split()]
    sc = oa.load_scenario("input-relay")
    n_claims = len(sc.claims) + len(oa.load_scenario(SCENARIOS[1]).claims)
    assert len(claims) == n_claims
    rows = [text for _, text in parsed.rows]
    # diagnostics: the diverged variant of input-relay, where and why it stopped
    relay_m1 = next(r for r in rows if r.startswith("relay-M1 diverged"))
    assert re.search(r"t = 4\.12\d*: diverged at t = 4\.12", relay_m1), relay_m1
    # V(t) where the Lyapunov monitor ran, and its verdict
    mimo = data["figures"][1]
    assert any(tr["yaxis"] and "V" in tr["hovertemplate"] for tr in mimo["data"])
    assert any("V never rose by more than" in r for r in rows)
    assert any("not monitored" in r for r in rows)
    assert any(a.get("id") == "command" for t, a in parsed.tags)


def test_event_log_is_capped_and_says_so(page):
    text = page.read_text(encoding="utf-8")
    assert f"the first {MAX_EVENTS_SHOWN} of 100000 events" in text
    busy = text[text.index("id='deadzone-stiffness-busy'"):text.index("id='sweep-deadzone-stiffness'")]
    assert busy.count("<td>gate</td>") == MAX_EVENTS_SHOWN
    assert page.stat().st_size < 20_000_000


def test_versions_and_command_are_on_the_page(page):
    text = page.read_text(encoding="utf-8")
    for name in ("oscadapt", "numpy", "scipy", "matplotlib", "plotly", "python"):
        assert f"<td>{name}</td>" in text
    assert "oscadapt report --out DIR input-relay mimo-theorem1.toml" in text


# -- the commands and their refusals ---------------------------------------------------------
def test_report_command_writes_the_page(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["report", "--out", str(out), "--engine", "fast", "--jobs", "1", "input-quadratic"]) == 0
    assert sorted(p.name for p in out.iterdir()) == [".oscadapt-output", "index.html"]
    text = (out / "index.html").read_text(encoding="utf-8")
    assert "id='input-quadratic'" in text and "--engine fast" in text
    assert main(["report", "--out", str(out), "--engine", "fast", "--jobs", "1", "input-quadratic"]) == 0


@pytest.mark.parametrize("how", ["unknown", "foreign-folder", "foreign-page"])
def test_bad_input_is_one_line(tmp_path, capsys, how):
    out = tmp_path / "out"
    args = ["report", "--out", str(out), "--engine", "fast", "input-quadratic"]
    if how == "unknown":
        args[-1] = "no-such-scenario"
    else:
        out.mkdir()
        if how == "foreign-page":
            prepare_output_dir(out).file("claims.md")  # oscadapt's folder, but not its index.html
        (out / ("notes.txt" if how == "foreign-folder" else "index.html")).write_text("mine")
    assert main(args) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1 and "Traceback" not in err
    assert {"unknown": "no-such-scenario", "foreign-folder": "did not write",
            "foreign-page": "index.html exists and oscadapt did not write it"}[how] in err
    if how != "unknown":
        assert sorted(p.name for p in out.iterdir() if p.name != ".oscadapt-output") == \
            ["index.html" if how == "foreign-page" else "notes.txt"]
        assert (out / ("notes.txt" if how == "foreign-folder" else "index.html")).read_text() == "mine"


def test_reproduce_and_sweep_write_the_page(tmp_path, capsys):
    rep = reproduce(tmp_path / "rep", engine="fast", ids=["input-quadratic"], jobs=1, report=True,
                    command="oscadapt reproduce --report")
    page = tmp_path / "rep" / "index.html"
    assert page in rep.files
    assert "href='fig16-input-quadratic.png'" in page.read_text(encoding="utf-8")
    out = tmp_path / "sweep"
    assert main(["sweep", "deadzone-stiffness", "--values", "controller.lambda3=1,10", "--out", str(out),
                 "--report"]) == 0
    text = (out / "index.html").read_text(encoding="utf-8")
    assert "id='sweep-deadzone-stiffness'" in text and "--report" in text
    (tmp_path / "taken").mkdir()
    (tmp_path / "taken" / "index.html").write_text("mine")
    assert main(["sweep", "deadzone-stiffness", "--values", "controller.lambda3=1,10", "--out",
                 str(tmp_path / "taken"), "--report"]) == 2
    assert "did not write" in capsys.readouterr().err


def test_sweep_maps_by_dimensions():
    """One grid axis gives lines, Monte-Carlo samples histograms, two axes heat maps."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        line = SweepSection.of(oa.sweep("deadzone-stiffness", values={"controller.lambda3": [1.0, 10.0]}))
        mc = SweepSection.of(oa.sweep("deadzone-stiffness", samples={"controller.lambda3": "uniform:1:10"}, n=8))
    assert {tr["type"] for tr in line.figure["data"]} == {"scatter"}
    assert {tr["type"] for tr in mc.figure["data"]} == {"histogram"}
    assert mc.summary["runs"] == 8


# -- in a browser ----------------------------------------------------------------------------
@pytest.fixture(scope="session")
def browser():
    """Headless Chromium (Debian's chromium and chromium-driver) through selenium, with its
    console and network logs; skipped, with the reason, where there is none."""
    webdriver = pytest.importorskip("selenium.webdriver", reason="selenium is not installed")
    from selenium.webdriver.chrome.service import Service

    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    driver_path = shutil.which("chromedriver")
    if not chromium or not driver_path:
        pytest.skip("no browser: install Debian's chromium and chromium-driver (.ci/run does)")
    os.environ.setdefault("SE_OFFLINE", "true")  # selenium never downloads a browser or driver
    options = webdriver.ChromeOptions()
    options.binary_location = chromium
    for arg in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu",
                "--window-size=1280,800", "--hide-scrollbars"):
        options.add_argument(arg)
    options.set_capability("goog:loggingPrefs", {"browser": "ALL", "performance": "ALL"})
    driver = webdriver.Chrome(service=Service(driver_path), options=options)
    yield driver
    driver.quit()


def _open(browser, page: Path, width: int = 1280, height: int = 800):
    """Open the page at a window size and wait until every figure is drawn."""
    browser.set_window_size(width, height)
    browser.get(page.as_uri())
    browser.set_script_timeout(60)
    browser.execute_async_script("""
        var done = arguments[arguments.length - 1];
        (function wait() {
          var figs = document.querySelectorAll('.figure');
          if (Array.from(figs).every(f => f._fullLayout)) done(); else setTimeout(wait, 50);
        })();""")
    return browser


@pytest.fixture(scope="session")
def loaded(browser, page):
    """The page opened in the browser, every figure drawn."""
    return _open(browser, page)


@pytest.fixture(scope="session")
def shots(tmp_path_factory) -> Path:
    folder = os.environ.get("OSCADAPT_SCREENSHOTS")
    path = Path(folder) if folder else tmp_path_factory.mktemp("report-screenshots")
    path.mkdir(parents=True, exist_ok=True)
    return path


def test_no_console_error_and_no_request(loaded, page):
    logs = loaded.get_log("browser")
    assert [e for e in logs if e["level"] in ("SEVERE", "ERROR")] == []
    urls = []
    for entry in loaded.get_log("performance"):
        message = json.loads(entry["message"])["message"]
        if message["method"] == "Network.requestWillBeSent":
            urls.append(message["params"]["request"]["url"])
    assert urls and all(u == page.as_uri() or u.startswith(("data:", "about:")) for u in urls), urls


def test_every_figure_draws_its_data(loaded):
    counts = loaded.execute_script("""
        return Array.from(document.querySelectorAll('.figure')).map(function (f) {
          var lines = Array.from(f.querySelectorAll('svg.main-svg path.js-line'))
                           .filter(p => (p.getAttribute('d') || '').split('L').length > 10).length;
          var maps = f.querySelectorAll('svg.main-svg g.hm image').length;
          return [f.id, lines, maps];
        });""")
    assert len(counts) == 4
    for fid, lines, maps in counts:
        assert lines + maps > 0, fid
    assert counts[-1][2] == 2  # the sweep's two heat maps


def test_filter_hides_rows(loaded):
    from selenium.webdriver.common.by import By

    box = loaded.find_element(By.ID, "filter")
    sections = loaded.find_elements(By.CSS_SELECTOR, "section.scenario")
    try:
        box.send_keys("mimo")
        shown = [s.get_attribute("id") for s in sections if s.is_displayed()]
        assert shown == ["mimo-theorem1"]
        assert loaded.find_element(By.ID, "shown").text == f"1 of {len(sections)} shown"
        box.clear()
        claim = oa.load_scenario("input-relay").claims[0]
        box.send_keys(claim.id)
        relay = loaded.find_element(By.ID, "input-relay")
        rows = relay.find_elements(By.CSS_SELECTOR, "tr.claim")
        visible = [r for r in rows if r.is_displayed()]
        assert 1 <= len(visible) < len(rows)
    finally:
        box.clear()
        loaded.execute_script("document.getElementById('filter').dispatchEvent(new Event('input'))")
    assert all(s.is_displayed() for s in sections)


def test_zooming_changes_the_axis_range(loaded, shots):
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By

    fig = loaded.find_element(By.ID, "fig-0")
    loaded.execute_script("arguments[0].scrollIntoView()", fig)
    before = loaded.execute_script("return arguments[0]._fullLayout.xaxis.range.slice()", fig)
    drag = fig.find_element(By.CSS_SELECTOR, "rect.nsewdrag")
    w, h = drag.size["width"], drag.size["height"]
    ActionChains(loaded).move_to_element_with_offset(drag, -w // 4, 0).click_and_hold() \
        .move_by_offset(w // 8, 10).move_by_offset(w // 8, 10).release().perform()
    after = loaded.execute_script("return arguments[0]._fullLayout.xaxis.range.slice()", fig)
    assert after[0] > before[0] and after[1] < before[1], (before, after)
    loaded.save_screenshot(str(shots / "report-zoomed.png"))
    print(f"screenshot of the zoomed figure: {shots / 'report-zoomed.png'}")


def test_screenshots_at_both_widths(loaded, page, shots):
    """The page at 1280x800 and at a phone's width (390 px), opened afresh at each: no
    horizontal scrolling of the page itself (wide tables scroll in their own box), no console
    error, screenshots kept."""
    try:
        for name, (w, h) in (("report-1280x800.png", (1280, 800)), ("report-phone.png", (390, 844))):
            _open(loaded, page, w, h)
            loaded.execute_script("return new Promise(r => setTimeout(r, 300))")
            assert [e for e in loaded.get_log("browser") if e["level"] in ("SEVERE", "ERROR")] == []
            overflow = loaded.execute_script(
                "return document.documentElement.scrollWidth - document.documentElement.clientWidth")
            assert overflow <= 1, (name, overflow)
            loaded.save_screenshot(str(shots / name))
            print(f"screenshot: {shots / name}")
    finally:
        _open(loaded, page)
