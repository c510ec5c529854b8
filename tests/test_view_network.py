"""pcckit view on a network: WebSocket handshakes only from the viewer's own page (a real WebSocket
client), a token and an explicit opt-in for a non-loopback address (and a real browser through
it), one line and exit 2 for a bad host or a busy port, recordings capped and never over another
file, and one line and exit 2 for every damaged recording."""

import os
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request

import pytest
from test_view import free_port, wait_until  # noqa: E402  (the view tests' helpers, as test_calibrate_cli imports)

CLI = [sys.executable, "-m", "pcckit.cli"]


def handshake(uri, origin=None, cookie=None):
    """A real WebSocket handshake with viser's subprotocol: ('open', first message size) or
    ('refused', HTTP status)."""
    import viser
    from websockets.exceptions import InvalidStatus
    from websockets.sync.client import connect

    headers = {}
    if origin is not None:
        headers["Origin"] = origin
    if cookie is not None:
        headers["Cookie"] = cookie
    try:
        with connect(uri, origin=None, additional_headers=headers, subprotocols=[f"viser-v{viser.__version__}"],
                     open_timeout=10) as ws:
            return "open", len(ws.recv(timeout=10))
    except InvalidStatus as exc:
        return "refused", exc.response.status_code


def http_get(url, host=None):
    request = urllib.request.Request(url, headers={"Host": host} if host else {})
    try:
        with urllib.request.urlopen(request, timeout=10) as response:
            return response.status, response.headers
    except urllib.error.HTTPError as exc:
        return exc.code, exc.headers


@pytest.fixture
def viewer(model, tmp_path):
    from pcckit.viz.view import Viewer

    made = []

    def make(**kwargs):
        kwargs.setdefault("port", free_port())
        kwargs.setdefault("record_dir", tmp_path)
        v = Viewer(model, "none", **kwargs)
        made.append(v)
        v.url = v.start()
        return v

    yield make
    for v in made:
        v.stop()


def test_websocket_only_from_the_viewers_own_origin(viewer):
    v = viewer()
    port = v.listener.port
    uri = f"ws://127.0.0.1:{port}"
    own = f"http://127.0.0.1:{port}"
    # the scene streams to the viewer's own page ...
    kind, size = handshake(uri, origin=own)
    assert kind == "open" and size > 0
    # ... and to nothing else: another site, a sandboxed frame, no Origin, another port, https
    for origin in ("http://evil.example.com", "null", None, f"http://127.0.0.1:{port + 1}", f"https://127.0.0.1:{port}",
                   f"http://localhost:{port}",  # the request went to 127.0.0.1: another origin
                   f"http://user@127.0.0.1:{port}"):
        assert handshake(uri, origin=origin) == ("refused", 403), origin
    assert len(v.guard.refused) == 7
    # a page of another site whose name rebinds to 127.0.0.1 (DNS rebinding) gets nothing either
    assert http_get(own + "/", host=f"evil.example.com:{port}")[0] == 403
    assert http_get(own + "/")[0] == 200
    # localhost is the same machine, under its own origin
    assert handshake(f"ws://localhost:{port}", origin=f"http://localhost:{port}")[0] == "open"


def test_a_remote_address_needs_the_opt_in_and_the_token(viewer, model):
    from pcckit.viz.view import Viewer
    from pcckit.viz.webguard import ServeError

    with pytest.raises(ServeError, match="--allow-remote"):
        Viewer(model, "none", host="0.0.0.0", port=free_port()).start()
    v = viewer(host="0.0.0.0", allow_remote=True)
    port, token = v.listener.port, v.listener.token
    assert token and len(token) >= 24 and f"?token={token}" in v.url
    base = f"http://127.0.0.1:{port}/"
    assert http_get(base)[0] == 403
    assert http_get(base + "?token=" + token[:-1] + "x")[0] == 403
    status, headers = http_get(base + "?token=" + token)
    assert status == 200
    cookie = headers["Set-Cookie"].split(";")[0]
    assert cookie == f"pcckit-view-token-{port}={token}" and "HttpOnly" in headers["Set-Cookie"]
    own = f"http://127.0.0.1:{port}"
    assert handshake(f"ws://127.0.0.1:{port}", origin=own) == ("refused", 403)  # no token
    assert handshake(f"ws://127.0.0.1:{port}", origin=own, cookie=f"pcckit-view-token-{port}=wrong") == ("refused", 403)
    assert handshake(f"ws://127.0.0.1:{port}", origin=own, cookie=cookie)[0] == "open"
    assert handshake(f"ws://127.0.0.1:{port}", origin="http://evil.example.com", cookie=cookie) == ("refused", 403)


@pytest.mark.skipif(not os.path.exists("/usr/bin/chromium"), reason="Debian's chromium is not installed")
def test_a_browser_opens_the_tokened_url(viewer):
    """The token in the URL becomes a cookie that the page's WebSocket carries: the scene loads."""
    from playwright.sync_api import sync_playwright

    v = viewer(host="0.0.0.0", allow_remote=True)
    url = f"http://127.0.0.1:{v.listener.port}/?token={v.listener.token}"
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path="/usr/bin/chromium",
                                    args=["--use-angle=swiftshader", "--enable-unsafe-swiftshader", "--no-sandbox"])
        try:
            page = browser.new_page()
            page.goto(url)
            page.wait_for_selector("canvas", timeout=60000)
            assert wait_until(lambda: page.locator("input:visible").count() >= 3, 30)  # the panel came over the socket
            other = browser.new_page()  # a fresh context: no cookie, no token
            response = other.goto(f"http://127.0.0.1:{v.listener.port}/")
            assert response.status == 403
        finally:
            browser.close()


def run_view(*args, timeout=60):
    return subprocess.run(CLI + ["view", *args], capture_output=True, text=True, timeout=timeout)


@pytest.mark.parametrize("host", ["bogus.invalid", "999.1.1.1"])
def test_an_unusable_host_is_one_line_and_exit_2(host):
    proc = run_view("--host", host, "--port", str(free_port()))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and f"--host {host}" in proc.stderr, proc.stderr
    assert "Traceback" not in proc.stderr


def test_lan_serving_needs_the_opt_in():
    proc = run_view("--host", "0.0.0.0", "--port", str(free_port()))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--allow-remote" in proc.stderr


def test_a_busy_port_exits_unless_retries_are_asked_for(model, tmp_path):
    from pcckit.viz.view import Viewer
    from pcckit.viz.webguard import ServeError

    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = busy.getsockname()[1]
        proc = run_view("--port", str(port))
        assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and f"port {port}" in proc.stderr
        assert "in use" in proc.stderr
        with pytest.raises(ServeError, match="in use"):
            Viewer(model, "none", port=port).start()
        v = Viewer(model, "none", port=port, port_retries=20)
        try:  # asked to: the next free port
            url = v.start()
            assert v.listener.port != port and url == f"http://127.0.0.1:{v.listener.port}/"
        finally:
            v.stop()


def test_record_dir_must_be_a_writable_directory(tmp_path):
    proc = run_view("--record-dir", str(tmp_path / "missing"), "--port", str(free_port()))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "--record-dir" in proc.stderr


def mcap_topics(path):
    from mcap.reader import make_reader

    with open(path, "rb") as fh:
        summary = make_reader(fh).get_summary()
    by_id = {c.id: c.topic for c in summary.channels.values()}
    return {by_id[k]: n for k, n in summary.statistics.channel_message_counts.items()}


def recorded_for(v, seconds):
    """Let the live loop run ``seconds`` of simulated time into the running recording."""
    start = v.sim_time
    assert wait_until(lambda: v.sim_time - start >= seconds, 30 + 5 * seconds)


def test_recordings_go_to_record_dir_under_new_names(viewer, tmp_path):
    v = viewer()
    first = v._on_record()
    assert first.parent == tmp_path and first.exists()  # the name is taken at once
    recorded_for(v, 0.3)
    assert v._on_record() == first
    second = v._on_record()  # started and stopped again within the same second
    recorded_for(v, 0.05)
    assert v._on_record() == second
    assert v.wait_for_recording(60)
    assert first != second and first.parent == second.parent == tmp_path
    for path in (first, second):
        counts = mcap_topics(path)
        assert counts["/pcckit/target"] == counts["/pcckit/tip/true"] > 0
    assert mcap_topics(first)["/pcckit/target"] >= 300
    assert v.last_recording in (first, second) and "recorded" in v.record_text  # the one finished last


def test_a_recording_never_overwrites_a_file(viewer, tmp_path, monkeypatch):
    import pcckit.viz.view as view

    monkeypatch.setattr(view.time, "time", lambda: 1.8e9)  # every recording gets the same stamp
    stamp = time.strftime("pcckit-%Y%m%d-%H%M%S", time.localtime(1.8e9)) + "-000"
    mine = tmp_path / f"{stamp}.mcap"
    mine.write_bytes(b"the user's file")
    v = viewer()
    path = v._on_record()
    assert path == tmp_path / f"{stamp}-1.mcap"
    recorded_for(v, 0.1)
    v._on_record()
    assert v.wait_for_recording(60)
    assert mine.read_bytes() == b"the user's file" and mcap_topics(path)["/pcckit/target"] > 0


def test_recordings_stop_at_their_caps(viewer, monkeypatch):
    import pcckit.viz.view as view

    monkeypatch.setattr(view, "RECORD_MAX_S", 0.25)
    v = viewer()
    path = v._on_record()
    assert wait_until(lambda: v.recording is None, 60)  # stopped by itself
    assert v.wait_for_recording(60)
    assert mcap_topics(path)["/pcckit/target"] == 250 and "0.25 s limit" in v.record_text
    monkeypatch.setattr(view, "RECORD_MAX_S", 600.0)
    monkeypatch.setattr(view, "RECORD_MAX_BYTES", 1)  # full after the first chunk the recorder writes
    path = v._on_record()
    assert wait_until(lambda: v.recording is None, 60)
    assert v.wait_for_recording(60)
    assert "MiB limit" in v.record_text and 0 < mcap_topics(path)["/pcckit/target"] < 5000


# ---- damaged recordings -----------------------------------------------------------------------
@pytest.fixture(scope="module")
def recording(tmp_path_factory):
    run = tmp_path_factory.mktemp("rec") / "run.mcap"
    subprocess.run(CLI + ["simulate", "--scenario", "circle", "--duration", "0.5", "--record", str(run), "--json"],
                   check=True, capture_output=True)
    return run


def replay_error(path):
    proc = run_view("--replay", str(path), "--port", str(free_port()))
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "Traceback" not in proc.stderr, proc.stderr
    return proc.stderr


def test_damaged_recordings_are_one_line_and_exit_2(recording, tmp_path):
    data = recording.read_bytes()
    empty = tmp_path / "empty.mcap"
    empty.write_bytes(b"")
    assert "an empty file" in replay_error(empty)
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: len(data) // 2])
    assert "ends early" in replay_error(cut)
    flipped = bytearray(data)
    middle = len(data) // 3
    flipped[middle: middle + 64] = bytes(b ^ 0xFF for b in flipped[middle: middle + 64])
    damaged = tmp_path / "flipped.mcap"
    damaged.write_bytes(bytes(flipped))
    assert "a damaged recording" in replay_error(damaged)
    foreign = tmp_path / "foreign.mcap"
    foreign.write_bytes(b"PK\x03\x04" + bytes(100))
    assert "not an MCAP file" in replay_error(foreign)


def test_a_recording_of_another_model_names_both(tmp_path):
    run = tmp_path / "two.mcap"
    subprocess.run(CLI + ["simulate", "--model", "rao2021-two-section", "--scenario", "circle", "--duration", "0.2",
                          "--record", str(run), "--json"], check=True, capture_output=True)
    err = replay_error(run)
    assert "rao2021-two-section" in err and "hku-triple" in err and "--model" in err


def test_the_recording_names_its_model(recording, model):
    from mcap.reader import make_reader

    with open(recording, "rb") as fh:
        meta = {m.name: m.metadata for m in make_reader(fh).iter_metadata()}
    assert meta["pcckit"] == {"model": model.name, "sections": str(model.n_sections), "tendons": str(model.n_tendons)}
