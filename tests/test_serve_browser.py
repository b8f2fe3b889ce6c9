"""The viewer in a real browser (headless Debian chromium through playwright): load a demo-like
house, ask "a place to cook", check the kitchen is ranked first and highlighted, ask a route,
open a room and the 3D view; screenshots go to out/serve-test/. Skipped without chromium."""

from pathlib import Path

import pytest
from map_fakes import corridor_bundle
from serve_browser import browser_missing, chromium_page, live_server
from serve_fixtures import grid_bundle, house_bundle

from questmaps.serve import create_app
from questmaps.topomap import write_bundle

pytestmark = pytest.mark.skipif(browser_missing() is not None, reason=str(browser_missing()))

SHOTS = Path(__file__).resolve().parents[1] / "out" / "serve-test"


@pytest.fixture(scope="module")
def maps_dir(tmp_path_factory):
    from questmaps.embed import build_text_embedder

    emb = build_text_embedder("minilm")  # the real sentence encoder, as `questmaps demo` uses
    root = tmp_path_factory.mktemp("maps")
    write_bundle(house_bundle(emb), root / "house")
    write_bundle(corridor_bundle(4, embedder=emb), root / "corridor")
    write_bundle(grid_bundle(40, emb, levels=2), root / "two_levels")
    return root, emb


def test_the_page_in_chromium(maps_dir):
    SHOTS.mkdir(parents=True, exist_ok=True)
    root, emb = maps_dir
    app = create_app(root, embedder=emb)  # the encoder loaded once for the whole test
    with live_server(app) as url, chromium_page() as (page, problems):
        # several maps: the list first
        page.goto(url + "/")
        page.wait_for_selector("body[data-ready='1']")
        assert page.locator("#maps li").all_inner_texts()[1].startswith("house")
        page.click("#maps a:text('house')")
        page.wait_for_selector("body[data-ready='1'] #rooms-layer path.room")
        ready = page.evaluate("window.__qm.timings.ready_ms")  # ms since navigation started
        # The 1 s target is a benchmark's (benchmarks/test_serve_speed.py, on an idle machine);
        # here, beside the rest of the suite on a loaded machine, only a page that stalls fails.
        assert 0 < ready < 5000, f"the page took {ready:.0f} ms to become interactive"
        assert page.locator("#rooms-layer path.room").count() == 7
        assert page.locator("#raster-layer image").count() == 1
        assert page.locator("#doors-layer path.door").count() == 6
        assert page.locator("#scalebar-text").inner_text().endswith("m")
        assert "kitchen" in page.locator("#labels-layer").text_content()

        page.fill("#query", "a place to cook")
        page.press("#query", "Enter")
        page.wait_for_selector("#results li")
        first = page.locator("#results li").first
        assert "kitchen" in first.inner_text() and "stove" in first.inner_text()
        kitchen = page.locator("#rooms-layer path.room[data-room-id='1']")
        assert "best" in kitchen.get_attribute("class")
        assert kitchen.get_attribute("fill") == "#fde725"  # the heatmap scale's most similar end
        assert page.locator("#rooms-layer path.best").count() == 1
        page.screenshot(path=str(SHOTS / "query.png"))

        page.select_option("#route-from", "4")  # bedroom
        page.select_option("#route-to", "1")  # kitchen
        page.click("#route-go")
        page.wait_for_selector("#route-layer polyline.route")
        text = page.locator("#route-text").inner_text()
        assert text.startswith("bedroom #4 → hallway #0 → kitchen #1"), text
        assert len(page.locator("#route-layer polyline").get_attribute("points").split()) == 5

        page.hover("#rooms-layer path.room[data-room-id='3']", force=True)
        assert page.locator("#tip").inner_text().startswith("#3 bathroom")
        page.click("#rooms-layer path.room[data-room-id='3']", force=True)  # the bathroom
        page.wait_for_selector("#room-objects li:text('toilet')")
        assert page.locator("#room-title").inner_text().endswith("#3 bathroom")
        page.screenshot(path=str(SHOTS / "route.png"))

        page.click("#tab-3d")
        page.wait_for_selector("#view3d-note:has-text('points'), #view3d-note:has-text('unavailable')")
        note = page.locator("#view3d-note").inner_text()
        assert "6,000 points" in note, note
        page.wait_for_timeout(300)
        page.screenshot(path=str(SHOTS / "3d.png"))

        page.goto(url + "/?map=two_levels")  # the level selector
        page.wait_for_selector("body[data-ready='1'] #rooms-layer path.room")
        assert page.locator("#levels button").count() == 2
        assert page.locator("#rooms-layer path.room").count() == 25
        page.click("#levels button[data-level='1']")
        assert page.locator("#rooms-layer path.room[data-room-id='25']").count() == 1
        assert page.locator("#rooms-layer path.room").count() == 15

        page.goto(url + "/docs")
        page.wait_for_selector(".op h3")
        assert "/api/query" in page.locator("#docs").inner_text()
        assert problems == []
