"""``warpose view`` against a hostile page, a hostile file and bad options (issue 22).

* Security 3: the viewer answers only requests addressed to it. Raw HTTP and WebSocket
  handshakes to 127.0.0.1 carrying another site's ``Origin`` or a DNS-rebinding ``Host`` get
  HTTP 403 and no scene data; the right Host and Origin still get the page and the scene.
* Security 4: strings from a result file (skeleton, variant, source, joint names, the file's own
  name) holding ``<img src=x onerror=...>``, ``<script>`` and markdown syntax show literally in
  Chromium (Debian's, driven by Playwright as in tests/test_view.py) and run nothing.
* Hangs: a port out of range, a host that does not resolve or is no address of this machine, a
  port in use: one ``warpose: error:`` line naming the option, exit 2, within seconds.
* Silent wrong: NaN link arrays are refused naming the field and the file; a runner-up
  hypothesis holding NaN is left out with a warning; a ``track.jsonl`` whose last line a kill
  cut off is shown without it, with a warning (a cut line in the middle is still an error).

The results are made without a search (the spider's rest pose, posed in NumPy), so no Warp
kernel is compiled here. Every server binds and every client connects to 127.0.0.1 only.
"""

from __future__ import annotations

import base64
import importlib.metadata
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from faultkit import api_refuses, files_under, first_line, interrupt, one_line_error, start, stop, timeout_s, warpose_cli
from warpose.errors import InputError, OptionError, WarposeWarning

ROOT = Path(__file__).resolve().parents[1]
ENV = {**os.environ, "PYTHONPATH": str(ROOT) + os.pathsep + os.environ.get("PYTHONPATH", "")}
VISER = importlib.metadata.version("viser")
XSS_IMG = '<img src=x onerror="window.__xss=1;document.title=\'pwned\'">'
XSS_SCRIPT = "<script>window.__xss2=1</script>**not bold** [link](http://evil.example) `code` www.evil.example &lt;"


def result_dict(**over) -> dict:
    """A result of the spider's rest pose 1.5 m in front of the camera (no search run)."""
    from warpose.record import PoseRecord
    from warpose.result import InferResult
    from warpose.skeleton import load_skeleton

    sk = load_skeleton("spider")
    g = sk.rest_genome()
    g[2] = 1.5
    r = InferResult(**PoseRecord.fields_of(sk, g), variant="full", seed=0, device="cpu", fitness=-1.0, evals=1000,
                    history=[], generations=1, seconds=0.1, n_points=0, sigma=0.01)
    d = r.to_dict()
    d.update(over)
    return json.loads(json.dumps(d))


def write(path: Path, d) -> Path:
    path.write_text(json.dumps(d))
    return path


class ViewProc:
    """``warpose view ... --port 0`` as a subprocess (the URL line read), stopped with SIGINT;
    its process group is killed if it does not start or stop in time (faultkit)."""

    def __init__(self, *args):
        self.proc = start([sys.executable, "-m", "warpose", "view", *map(str, args), "--port", "0"],
                          stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV)
        try:
            line = first_line(self.proc, 60)
            assert line.startswith("warpose view: http://127.0.0.1:"), (line, self.proc.stderr.read() if self.proc.poll() else "")
        except BaseException:
            stop(self.proc, signal.SIGKILL)
            raise
        self.first_line = line
        self.url = line.split()[2]
        self.port = int(self.url.rsplit(":", 1)[1])

    def stop(self):
        return interrupt(self.proc, 30)


def raw_request(port: int, headers: dict, *, websocket: bool, listen: float = 0.0) -> tuple[str, bytes]:
    """Send one HTTP GET (a WebSocket handshake where ``websocket``) to 127.0.0.1:``port`` with
    exactly ``headers`` (Host included) and read the answer until the server closes or
    ``listen`` seconds pass. Returns (status line, everything after the response head)."""
    lines = ["GET / HTTP/1.1", *(f"{k}: {v}" for k, v in headers.items())]
    if websocket:
        lines += ["Upgrade: websocket", "Connection: Upgrade", "Sec-WebSocket-Version: 13",
                  f"Sec-WebSocket-Key: {base64.b64encode(os.urandom(16)).decode()}",
                  f"Sec-WebSocket-Protocol: viser-v{VISER}"]
    else:
        lines += ["Connection: close"]
    data = b""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout_s(10)) as s:
        s.sendall(("\r\n".join(lines) + "\r\n\r\n").encode())
        end = time.monotonic() + (listen or timeout_s(10))  # a refusal or a page: until the server closes
        s.settimeout(0.25)
        while time.monotonic() < end:
            try:
                chunk = s.recv(65536)
            except socket.timeout:
                continue
            if not chunk:
                break
            data += chunk
    head, _, body = data.partition(b"\r\n\r\n")
    return head.split(b"\r\n", 1)[0].decode(errors="replace"), body


# ----------------------------------------------------------------------- Security 3: Host and Origin


@pytest.fixture(scope="module")
def running(tmp_path_factory):
    d = tmp_path_factory.mktemp("viewsec")
    v = ViewProc(write(d / "r.json", result_dict()))
    try:
        yield v
    finally:
        rc, out, err = v.stop()
        assert rc == 0, err[-2000:]


def test_a_websocket_from_another_sites_page_is_refused_with_403_and_gets_no_scene_data(running):
    for origin in ("http://evil.example", f"http://evil.example:{running.port}", "null",
                   f"https://127.0.0.1:{running.port}", f"http://127.0.0.1:{running.port + 1}",
                   f"http://127.0.0.1.evil.example:{running.port}"):
        status, body = raw_request(running.port, {"Host": f"127.0.0.1:{running.port}", "Origin": origin}, websocket=True)
        assert status.startswith("HTTP/1.1 403"), (origin, status)
        assert body.startswith(b"Forbidden: Origin") and len(body) < 300, (origin, body[:300])  # no scene data


def test_a_foreign_host_dns_rebinding_is_refused_for_the_page_and_the_websocket(running):
    for host in ("evil.example", f"evil.example:{running.port}", f"127.0.0.1:{running.port + 1}",
                 f"localhost.evil.example:{running.port}", f"127.0.0.1:{running.port}@evil.example"):
        status, body = raw_request(running.port, {"Host": host}, websocket=False)
        assert status.startswith("HTTP/1.1 403"), (host, status)
        assert b"<html" not in body.lower() and body.startswith(b"Forbidden: Host"), (host, body[:300])
        status, body = raw_request(running.port, {"Host": host, "Origin": f"http://{host}"}, websocket=True)
        assert status.startswith("HTTP/1.1 403") and len(body) < 300, (host, status, body[:300])
    status, body = raw_request(running.port, {}, websocket=True)  # no Host at all
    assert status.startswith(("HTTP/1.1 403", "HTTP/1.1 400")), status


def test_the_right_host_and_origin_still_get_the_page_and_the_scene(running):
    p = running.port
    for host in (f"127.0.0.1:{p}", f"localhost:{p}", f"LOCALHOST:{p}", f"[::1]:{p}"):
        status, body = raw_request(p, {"Host": host}, websocket=False)
        assert status.startswith("HTTP/1.1 200"), (host, status)
    for host in (f"127.0.0.1:{p}", f"localhost:{p}", f"[::1]:{p}"):
        status, body = raw_request(p, {"Host": host, "Origin": f"http://{host}"}, websocket=True, listen=4.0)
        assert status.startswith("HTTP/1.1 101"), (host, status)
        assert len(body) > 5_000, (host, len(body))  # the scene (capsules of 8 links) arrived
    status, body = raw_request(p, {"Host": f"127.0.0.1:{p}"}, websocket=True, listen=2.0)  # no Origin: no browser
    assert status.startswith("HTTP/1.1 101"), status


def test_the_host_and_origin_check_directly():
    from websockets.datastructures import Headers

    from warpose.view import _foreign

    def why(names=(), local=("127.0.0.1", 8080), **h):
        return _foreign(Headers([(k.replace("_", "-"), v) for k, v in h.items()]), local, set(names))

    assert why(Host="127.0.0.1:8080") == "" and why(Host="localhost:8080", Origin="http://localhost:8080") == ""
    assert why(Host="[::1]:8080", Origin="http://[::1]:8080") == ""
    assert "Origin 'http://evil.example'" in why(Host="127.0.0.1:8080", Origin="http://evil.example")
    assert "Host 'evil.example:8080'" in why(Host="evil.example:8080")
    assert "Host" in why(Host="127.0.0.1:8081") and "Host" in why(Host="127.0.0.1:x")
    assert "Host" in why(Host="127.0.0.1") and why(Host="127.0.0.1", local=("127.0.0.1", 80)) == ""  # port 80 implied
    assert "Host headers" in why()
    # served on another address: that address (the connection's, or the --host name) is also this server
    assert why(local=("192.168.1.5", 8080), Host="192.168.1.5:8080", Origin="http://192.168.1.5:8080") == ""
    assert why(names={"myhost.lan"}, local=("192.168.1.5", 8080), Host="MyHost.lan:8080") == ""
    assert "Host" in why(names={"myhost.lan"}, local=("192.168.1.5", 8080), Host="evil.example:8080")


# ----------------------------------------------------------------------- Security 4: stored XSS



@pytest.mark.slow
def test_strings_from_the_file_show_literally_in_chromium_and_run_no_script(tmp_path, browser):
    d = result_dict(skeleton=XSS_IMG, variant=XSS_SCRIPT, source=XSS_IMG + ".ply")
    d["joint_names"][0] = XSS_IMG
    folder = tmp_path / "<img src=x onerror=window.__xss3=1>"
    folder.mkdir()
    v = ViewProc(write(folder / "r.json", d))
    try:
        page = browser.new_page(viewport={"width": 1280, "height": 800})
        page.set_default_timeout(timeout_s(30_000))  # every wait of the page, scaled
        page.goto(v.url)
        page.wait_for_function("() => window.__viserMutable && window.__viserMutable.nodeRefFromName"
                               " && Object.keys(window.__viserSceneTree.getState()).some(n => n.startsWith('/fit/joints/'))"
                               " && document.body.innerText.includes('Links by side')", timeout=timeout_s(90_000))
        page.wait_for_timeout(1500)  # any onerror of a broken image would have fired by now
        got = page.evaluate("""() => ({
            xss: [window.__xss, window.__xss2, window.__xss3], title: document.title, text: document.body.innerText,
            imgs: document.querySelectorAll('img[src="x"]').length,
            handlers: [...document.querySelectorAll('*')].filter(e => e.hasAttribute('onerror')).length,
            scripts: [...document.querySelectorAll('script')].filter(s => s.textContent.includes('__xss')).length,
            links: [...document.querySelectorAll('a')].filter(a => (a.href || '').includes('evil.example')).length})""")
        assert got["xss"] == [None, None, None], got["xss"]
        assert got["title"] != "pwned"
        assert got["imgs"] == 0 and got["handlers"] == 0 and got["scripts"] == 0 and got["links"] == 0, got
        text = got["text"]
        assert XSS_IMG in text  # the skeleton name, as written in the file
        assert XSS_SCRIPT in text  # the variant: no script, no bold, no link, no code span
        assert "<img src=x onerror=window.__xss3=1>" in text  # the file's folder, in its path
        assert f"its source {XSS_IMG}.ply is not found" in text  # the note about the missing cloud
        assert "www.evil.example" in text
    finally:
        rc, out, err = v.stop()
    assert rc == 0, err[-2000:]


def test_markdown_escape_is_a_code_span_that_holds_the_text_as_written():
    from warpose.view import _md

    for s in (XSS_IMG, XSS_SCRIPT, "a_b*c*_d_ # h \\ | ~x~ <!-- c --> &amp; &#60; www.evil.example a@evil.example",
              "`", "``x```", " `lead and trail` ", "ünïcode ✓"):
        e = _md(s)
        fence = re.match(r"`+", e).group(0)
        assert e.endswith(" " + fence) and e.startswith(fence + " ")
        inner = e[len(fence) + 1:-len(fence) - 1]
        assert inner == s.strip() and "`" * len(fence) not in inner  # nothing closes the span early
    assert _md("line one\n# heading\r\n\tx\x00y") == "` line one # heading x y `"  # no new markdown block
    assert len(_md("x" * 10_000)) < 420


# ----------------------------------------------------------------------- hangs: options refused up front


@pytest.mark.parametrize("args, names", [
    (["--port", "70000"], ["--port", "0 to 65535", "70000"]),
    (["--port", "-1"], ["--port", "0 to 65535"]),
    (["--port", "http"], ["--port", "port number"]),
    (["--host", "256.1.1.1"], ["--host 256.1.1.1", "no such address"]),
    (["--host", "no-such-host.invalid"], ["--host no-such-host.invalid", "no such address"]),
    (["--host", "192.0.2.1"], ["--host 192.0.2.1", "not an address of this machine"]),  # TEST-NET-1, not ours
    (["--host", ""], ["--host", "give an address"]),
])
def test_a_bad_port_or_host_is_one_line_within_seconds(tmp_path, args, names):
    r = write(tmp_path / "r.json", result_dict())
    t = time.monotonic()
    p = warpose_cli("view", r, *args, timeout=60, env={"PYTHONPATH": ENV["PYTHONPATH"]})
    assert time.monotonic() - t < timeout_s(30)  # a refusal, not a hang (scaled: the process's start-up counts)
    one_line_error(p, names)
    assert p.stdout == ""  # nothing served
    assert files_under(tmp_path) == ["r.json"]


def test_a_port_in_use_is_refused_naming_it(tmp_path):
    r = write(tmp_path / "r.json", result_dict())
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        s.listen()
        port = s.getsockname()[1]
        p = warpose_cli("view", r, "--port", port, timeout=60, env={"PYTHONPATH": ENV["PYTHONPATH"]})
        one_line_error(p, [f"--port {port}", "already in use"])
        assert p.stdout == ""
        from warpose.view import load_frames, Viewer

        api_refuses(OptionError, Viewer, load_frames(r), port=port, names=[f"--port {port}", "in use"])


def test_the_api_checks_the_port_and_host_before_serving(tmp_path):
    from warpose.view import load_frames, serve

    r = write(tmp_path / "r.json", result_dict())
    for kw, names in (({"port": 70000}, ["--port", "70000"]), ({"port": -1}, ["--port"]), ({"port": 8080.5}, ["--port"]),
                      ({"host": "256.1.1.1"}, ["--host 256.1.1.1"]), ({"host": "no-such-host.invalid"}, ["--host"])):
        api_refuses(OptionError, serve, r, **kw, names=names)
    assert len(load_frames(r)) == 1


def test_a_host_that_is_not_loopback_is_served_with_a_warning(tmp_path, monkeypatch):
    import warpose.view as view

    calls = []
    monkeypatch.setattr(view, "_probe", lambda infos, port: calls.append(("probe", port)))  # bind nothing
    monkeypatch.setattr(view, "_guarded_server", lambda host, port: (_ for _ in ()).throw(OptionError("stop here")))
    warned = []
    with pytest.raises(OptionError, match="stop here"):
        view.Viewer(view.load_frames(write(tmp_path / "r.json", result_dict())), host="0.0.0.0", port=0,
                    warn=warned.append)
    assert len(warned) == 1 and "--host 0.0.0.0 is not a loopback address" in warned[0] and "no password" in warned[0]
    warned.clear()
    with pytest.raises(OptionError, match="stop here"):
        view.Viewer(view.load_frames(tmp_path / "r.json"), host="127.0.0.1", port=0, warn=warned.append)
    assert warned == []


# ----------------------------------------------------------------------- silent wrong: NaN, cut lines


@pytest.mark.parametrize("field", ["link_origin", "link_rotation", "link_length", "link_radius", "joint_positions"])
def test_nan_in_a_results_link_arrays_is_refused_naming_the_field_and_the_file(tmp_path, field):
    from warpose.view import load_frames

    d = result_dict()
    a = np.asarray(d[field], dtype=float)
    a.flat[1] = math.nan if field != "link_radius" else math.inf
    d[field] = a.tolist()
    r = write(tmp_path / "bad_result.json", d)  # json writes NaN / Infinity
    assert "NaN" in r.read_text() or "Infinity" in r.read_text()
    api_refuses(InputError, load_frames, r, names=[str(r), field, "NaN or infinite"])
    p = warpose_cli("view", r, timeout=60, env={"PYTHONPATH": ENV["PYTHONPATH"]})
    one_line_error(p, [str(r), repr(field), "NaN or infinite"])
    assert p.stdout == ""
    # in a sequence: the frame's line is named
    track = tmp_path / "track.jsonl"
    track.write_text(json.dumps(result_dict()) + "\n" + json.dumps(d) + "\n")
    api_refuses(InputError, load_frames, track, names=[f"{track}:2", field])


def test_a_runner_up_hypothesis_holding_nan_is_left_out_with_a_warning(tmp_path):
    from warpose.view import load_frames

    good = result_dict()
    nan_genome = list(good["genome"])
    nan_genome[9] = math.nan
    nan_links = {k: good[k] for k in ("link_origin", "link_rotation", "link_length", "link_radius")}
    nan_links["link_origin"] = [[math.nan, 0.0, 1.0]] + nan_links["link_origin"][1:]
    d = dict(good, hypotheses=[{"genome": nan_genome, "fitness": -2.0}, {"genome": good["genome"], "fitness": -3.0},
                               nan_links])
    r = write(tmp_path / "r.json", d)
    warned = []
    frames = load_frames(r, warn=warned.append)
    assert len(frames[0].hypotheses) == 1 and frames[0].hypotheses[0][1] == -3.0
    assert len(warned) == 2, warned
    assert f"{r}: hypotheses[0]: 'genome' holds 1 NaN" in warned[0] and "not shown" in warned[0]
    assert f"{r}: hypotheses[2]: 'link_origin' holds 1 NaN" in warned[1]
    with pytest.warns(WarposeWarning) as rec:  # the API without warn=: warnings.warn
        load_frames(r)
    assert [str(w.message) for w in rec] == warned
    v = ViewProc(r)
    rc, out, err = v.stop()
    assert rc == 0, err
    assert f"warpose: warning: {r}: hypotheses[0]: 'genome' holds 1 NaN" in err
    assert f"warpose: warning: {r}: hypotheses[2]: 'link_origin'" in err


def _track_lines(n: int) -> list[str]:
    out = []
    for i in range(n):
        d = result_dict(fitness=-1.0 - i)
        d["track"] = {"frame": i}
        out.append(json.dumps(d))
    return out


def test_a_track_whose_last_line_a_kill_cut_off_is_shown_without_it_with_a_warning(tmp_path):
    from warpose.view import load_frames

    lines = _track_lines(3)
    track = tmp_path / "track.jsonl"
    track.write_text(lines[0] + "\n" + lines[1] + "\n" + lines[2][: len(lines[2]) // 2])  # killed while writing line 3
    before = track.read_bytes()
    warned = []
    frames = load_frames(track, warn=warned.append)
    assert [f.result["fitness"] for f in frames] == [-1.0, -2.0]
    assert len(warned) == 1 and f"{track}:3: the last line is cut off" in warned[0] and "2 lines before it" in warned[0]
    v = ViewProc(track)
    rc, out, err = v.stop()
    assert rc == 0 and "(2 frames;" in v.first_line, (v.first_line, err)
    assert f"warpose: warning: {track}:3: the last line is cut off" in err
    assert track.read_bytes() == before  # the viewer reads; it trims nothing in the file


def test_a_complete_last_line_without_newline_is_kept_and_a_cut_line_in_the_middle_is_an_error(tmp_path):
    from warpose.view import load_frames

    lines = _track_lines(3)
    whole = tmp_path / "whole.jsonl"
    whole.write_text("\n".join(lines))  # hand-written: no newline after the last line
    warned = []
    assert len(load_frames(whole, warn=warned.append)) == 3 and warned == []
    middle = tmp_path / "middle.jsonl"
    middle.write_text(lines[0] + "\n" + lines[1][:40] + "\n" + lines[2] + "\n")
    api_refuses(InputError, load_frames, middle, names=[f"{middle}:2", "not JSON"])
    p = warpose_cli("view", middle, timeout=60, env={"PYTHONPATH": ENV["PYTHONPATH"]})
    one_line_error(p, [f"{middle}:2", "not JSON"])
    assert p.stdout == ""
    cut_after_newline = tmp_path / "cut2.jsonl"  # a cut line that ends in a newline is no kill: still an error
    cut_after_newline.write_text(lines[0] + "\n" + lines[1][:40] + "\n")
    api_refuses(InputError, load_frames, cut_after_newline, names=[f"{cut_after_newline}:2", "not JSON"])
