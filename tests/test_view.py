"""The live view: its state, the world's frames (published only while a viewer subscribes), and the
page in a real headless Chromium against a real run and a trace (docs/DESIGN.md §7)."""

from __future__ import annotations

import asyncio
import json
import os
import shutil
import subprocess
import sys
import threading
import time
import urllib.request
import uuid
from pathlib import Path

import numpy as np
import pytest
from background_run import background_run, stop

from srmr_actors.transport import keys
from srmr_actors.transport.bus import Bus
from srmr_actors.transport.codec import WORLD, Header, encode
from srmr_actors.transport.config import free_port, zenoh_config
from srmr_actors.view.feed import FrameFeed
from srmr_actors.view.server import LiveSource, TraceSource, serve
from srmr_actors.view.state import ViewState
from tools.view_cli import source_of
from world import Lattice

ROOT = Path(__file__).resolve().parents[1]
SRMR = [sys.executable, "-m", "tools.cli"]
OLD_TRACE = ROOT / "tests" / "data" / "old-format-trace.mcap"
CHROMIUM = "/usr/bin/chromium"
CHROMIUM_ARGS = ["--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--no-first-run"]
RUN = "viewtest"


def _msg(body: dict, *, ep: int = 0, t: int = 0, src: int = WORLD, run: str = RUN) -> bytes:
    return encode(Header(run, ep, t, src, 0, 1), body)


def test_the_view_state_follows_frames_rewards_and_agreement_and_ignores_foreign_messages():
    state = ViewState(RUN)
    cells = np.array([[0, 0], [1, 0], [1, 1]], np.int32)
    state.frame(_msg({"pos": cells.ravel(), "terrain": np.array([4, 0], np.int32)}, ep=2, t=7))
    assert (state.episode, state.t, state.pos, state.terrain) == (3, 7, cells.tolist(), [[4, 0]])
    state.frame(_msg({"pos": np.zeros(4, np.int32), "terrain": np.zeros(0, np.int32)}, run="other"))
    reward_round = {"deg": 1, "w": 2.0, "idx": np.zeros(0, np.int32), "n_val": np.zeros(0), "e_val": np.zeros(0),
                    "size": 0}
    state.agreement(_msg({**reward_round, "r": 100.0}, ep=0, t=0, src=3))  # before any start: K is not known
    state.control(_msg({"cmd": "start", "n": 3, "rounds": 3}, ep=0))
    state.control(_msg({"cmd": "end", "reward": 0.5}, ep=0))
    state.control(_msg({"cmd": "end", "reward": 1.5}, ep=1))
    state.control(_msg({"cmd": "end", "reward": 9.0}, ep=1))  # a duplicate end is not a new episode
    for ep, estimates in ((0, ([1.0, 3.0, 8.0], [2.0, 2.5, 3.0])), (1, ([0.0, 4.0], [1.0, 2.0]))):
        for k, values in enumerate(zip(*estimates)):
            for src, r in enumerate(values):
                state.agreement(_msg({**reward_round, "r": r * 2}, ep=ep, t=k, src=src))
    theta = {"deg": 1, "r": 0.0, "w": 1.0, "idx": np.zeros(0, np.int32), "n_val": np.zeros(0),
             "e_val": np.zeros(0), "size": 2304}
    state.agreement(_msg(theta, ep=0, t=3, src=0))  # a theta-mixing round (t >= K), its table still unchanged
    snap = state.snapshot()
    assert snap["n_modules"] == 3 and snap["rewards"] == [[1, 0.5], [2, 1.5]]
    # the finished episode (wire ep 0 while ep 1 is under way): max - min per round
    assert snap["agreement"] == {"episode": 1, "rounds": [0, 1, 2], "disagreement": [1.0, 0.5, 5.0]}
    assert state.snapshot(rewards_from=1)["rewards"] == [[2, 1.5]]
    assert state.rejected == 1 and json.loads(json.dumps(snap)) == snap


async def test_the_world_publishes_frames_only_while_a_viewer_subscribes():
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    lat = Lattice([(0, 0), (1, 0)])

    async def settle(predicate, timeout: float = 10.0) -> bool:
        deadline = time.monotonic() + timeout
        while not predicate() and time.monotonic() < deadline:
            await asyncio.sleep(0.02)
        return predicate()

    async with Bus(zenoh_config(listen=[endpoint])) as world, Bus(zenoh_config(connect=[endpoint])) as other:
        feed = FrameFeed(world, RUN, np.zeros((0, 2)))
        recorder = other.subscribe(keys.all_keys(RUN))  # what srmr run --trace subscribes to
        await asyncio.sleep(0.5)
        for t in range(5):
            feed.show(0, t, lat)
        assert not feed.watched and feed.sent == 0  # a recorder is no viewer: nothing built, nothing sent
        viewer = other.subscribe(keys.view_frames(RUN))
        assert await settle(lambda: feed.watched)
        feed.show(0, 5, lat)
        state = ViewState(RUN)
        state.frame((await viewer.get(10)).payload)
        assert (state.t, state.pos) == (5, [[0, 0], [1, 0]]) and feed.sent == 1
        viewer.close()
        assert await settle(lambda: not feed.watched)
        feed.show(0, 6, lat)
        assert feed.sent == 1 and len(recorder) == 0


async def test_a_trace_is_served_one_episode_at_a_time_on_loopback_only():
    ready: asyncio.Future[str] = asyncio.get_running_loop().create_future()
    stop = asyncio.Event()
    server = asyncio.create_task(serve(TraceSource(OLD_TRACE), on_ready=ready.set_result, stop=stop))
    try:
        url = await asyncio.wait_for(ready, 30)
        assert url.startswith("http://127.0.0.1:")

        def get(path: str, host: str | None = None):
            request = urllib.request.Request(url + path, headers={"Host": host} if host else {})
            try:
                with urllib.request.urlopen(request, timeout=90) as r:  # the first episode loads the compiled kernels
                    return r.status, r.read()
            except urllib.error.HTTPError as exc:
                return exc.code, exc.read()

        status, body = await asyncio.to_thread(get, "api/trace")
        summary = json.loads(body)
        assert status == 200 and summary["episodes"] == [1] and summary["n_modules"] == 2
        assert summary["rewards"] == [[1, 0.0]]
        status, body = await asyncio.to_thread(get, "api/trace/episode/1")
        episode = json.loads(body)
        assert status == 200 and len(episode["frames"]) == 3 and episode["frames"][0] == [[0, 0], [1, 0]]
        assert episode["agreement"]["rounds"] == [0]
        assert (await asyncio.to_thread(get, "api/trace/episode/2"))[0] == 404
        assert (await asyncio.to_thread(get, "api/trace", "attacker.example"))[0] == 403
        status, page = await asyncio.to_thread(get, "")
        assert status == 200 and b"http" not in page.replace(b"http://www.w3.org", b"")  # nothing from elsewhere
    finally:
        stop.set()
        await asyncio.wait_for(server, 30)


# --- the page in a real browser ----------------------------------------------------------------


@pytest.fixture
def browser_page(tmp_path):
    """A page of a headless Chromium with a fresh profile; skipped where there is none, except in CI."""
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        sync_playwright = None
    missing = "the playwright package" if sync_playwright is None else None
    if missing is None and not Path(CHROMIUM).exists() and shutil.which("chromium") is None:
        missing = f"a Chromium at {CHROMIUM} (apt-get install chromium)"
    if missing:
        if os.environ.get("CI") == "true":
            pytest.fail(f"the browser test needs {missing}; .ci/run installs it")
        pytest.skip(f"no browser here: the test needs {missing}")
    with sync_playwright() as p:
        context = p.chromium.launch_persistent_context(
            str(tmp_path / "profile"), executable_path=CHROMIUM if Path(CHROMIUM).exists() else shutil.which("chromium"),
            headless=True, args=CHROMIUM_ARGS)
        try:
            yield context.new_page()
        finally:
            context.close()


@pytest.fixture
def viewed_run(tmp_path):
    """``srmr run --view`` of a 4x3 robot, long enough to watch; stopped on every path."""
    out = tmp_path / "run"
    proc = subprocess.Popen([*SRMR, "run", "--view", "--shape", "4x3", "--episodes", "100000", "--steps", "10",
                             "--rounds", "3", "--run-id", f"v{uuid.uuid4().hex[:8]}",
                             "--endpoint", f"tcp/127.0.0.1:{free_port()}", "--out", str(out)],
                            cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.DEVNULL, text=True)
    lines: list[str] = []
    reader = threading.Thread(target=lambda: lines.extend(iter(proc.stdout.readline, "")), daemon=True)
    reader.start()
    try:
        deadline = time.monotonic() + 90
        while not any(line.startswith("live view: ") for line in lines) and time.monotonic() < deadline:
            assert proc.poll() is None, f"srmr run --view exited: {lines}"
            time.sleep(0.1)
        address = next((line.split()[2] for line in lines if line.startswith("live view: ")), None)
        assert address is not None, f"no live view address within 90 s: {lines}"
        yield address, proc
    finally:
        stop(proc)


@pytest.mark.timeout(240)
def test_the_page_draws_every_module_of_a_live_run_and_its_episode_counter_advances(browser_page, viewed_run,
                                                                                    tmp_path):
    address, proc = viewed_run
    assert address.startswith("http://127.0.0.1:")
    page = browser_page
    page.goto(address)
    page.wait_for_function("Number(document.getElementById('episode').textContent) > 0", timeout=90_000)
    assert page.locator("#lattice .module").count() == 12  # the 4x3 robot's modules, one square each
    first = int(page.inner_text("#episode"))
    page.wait_for_function(f"Number(document.getElementById('episode').textContent) > {first + 2}",
                           timeout=60_000)
    page.wait_for_function("Number(document.getElementById('reward-count').textContent) > 0", timeout=30_000)
    assert page.locator("#rewards polyline").count() == 1 and page.locator("#agreement polyline").count() == 1
    assert page.locator("#trace-controls").is_hidden()
    page.screenshot(path=str(tmp_path / "live-view.png"), full_page=True)
    assert proc.poll() is None


@pytest.mark.timeout(120)
def test_the_page_shows_a_trace_with_a_slider(browser_page):
    ready: list[str] = []
    stop = asyncio.Event()
    loop = asyncio.new_event_loop()
    server = threading.Thread(target=loop.run_until_complete, args=(serve(TraceSource(OLD_TRACE), on_ready=ready.append,
                                                                          stop=stop),), daemon=True)
    server.start()
    try:
        deadline = time.monotonic() + 30
        while not ready and time.monotonic() < deadline:
            time.sleep(0.05)
        page = browser_page
        page.goto(ready[0])
        page.wait_for_function("document.querySelectorAll('#lattice .module').length === 2", timeout=30_000)
        assert page.get_attribute("#slider", "max") == "2" and page.inner_text("#episode") == "1"
        page.locator("#slider").fill("2")
        page.wait_for_function("document.getElementById('t').textContent === '2'", timeout=10_000)
    finally:
        loop.call_soon_threadsafe(stop.set)
        server.join(30)


def _run_of(source: LiveSource) -> tuple[str, str, float]:
    return source.endpoint, source.run, source.options().startup_timeout


@pytest.mark.procs
@pytest.mark.timeout(240)
def test_srmr_view_of_a_default_run_shows_it_says_when_it_ended_and_closed_tabs_leave_no_traceback(
        browser_page, tmp_path):
    out, view_err = tmp_path / "run", tmp_path / "view.stderr"
    six_modules = "document.querySelectorAll('#lattice .module').length === 6"  # the 3x2 robot
    with background_run(out, "--episodes", "30", first_episode=False) as run, view_err.open("w") as err:
        view = subprocess.Popen([*SRMR, "view", str(out), "--timeout", "60"], cwd=ROOT,
                                stdout=subprocess.PIPE, stderr=err, text=True)
        try:
            said = view.stdout.readline()  # "srmr view of run ID at ENDPOINT: URL (Ctrl-C stops)"
            assert said.startswith("srmr view of run "), said + view_err.read_text()
            page = browser_page
            page.goto(said.split(": ")[1].split()[0])
            page.wait_for_function(six_modules, timeout=60_000)
            closed = page.context.new_page()  # a second tab, closed while its stream is open
            closed.goto(page.url)
            closed.wait_for_function(six_modules, timeout=30_000)
            closed.close()
            time.sleep(0.5)
            assert run.poll() is None, "the run ended before the tab closed: its stream was never written to"
            assert run.wait(120) == 0
            page.wait_for_function("document.getElementById('status').textContent.includes('run has ended')",
                                   timeout=30_000)
            assert page.evaluate(six_modules) and page.locator("#rewards polyline").count() == 1
            assert "has ended (the world stopped it: finished)" in view.stdout.readline()
            page.screenshot(path=str(tmp_path / "view-finished.png"), full_page=True)
            page.close()
            time.sleep(1.0)
            assert view.poll() is None  # the view outlives its run
        finally:
            stop(view)
    for stderr in (view_err, out.with_name("run.stderr")):
        assert "Traceback" not in stderr.read_text(), stderr.read_text()


async def test_srmr_view_finds_the_run_by_results_directory_endpoint_or_trace(tmp_path):
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    (tmp_path / "config.json").write_text(json.dumps({"config": {}, "options": {"endpoint": endpoint, "run": RUN}}))
    assert _run_of(source_of(str(tmp_path), None, None, 3.0)) == (endpoint, RUN, 3.0)
    assert source_of(str(tmp_path), None, None).observer is None  # no observer.key: no credential
    assert source_of(str(OLD_TRACE), None, None) == TraceSource(OLD_TRACE)
    for target, message in ((str(tmp_path / "none"), "holds no config.json"), (None, "say what to show"),
                            (str(tmp_path / "gone.mcap"), "does not exist")):
        with pytest.raises(ValueError, match=message):
            source_of(target, None, None)
    async with Bus(zenoh_config(listen=[endpoint])) as world:
        with world.token(keys.alive_world(RUN)):
            found = await asyncio.to_thread(source_of, None, endpoint, None, 20.0)
    assert _run_of(found) == (endpoint, RUN, 20.0)


def test_the_bench_measures_the_frame_hook_unwatched_and_watched():
    from tools.bench_view import frame_cost

    cost = frame_cost(unwatched=2000, watched=50)
    assert cost["unwatched_sent"] == 0 and cost["unwatched_ns"] > 0 and cost["watched_us"] > 0
