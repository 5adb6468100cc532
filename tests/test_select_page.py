"""``hclt track --select``: the page, driven in a real headless browser, starts a run
from the boxes drawn on it and shows the run's end; bad selections are refused with one
message and nothing written; a page closed before the start ends the command."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
import threading
import urllib.error
import urllib.request

import pytest
from browser import chromium

URL = re.compile(r"select the target\(s\): (http://\S+)")


class Hclt:
    """``hclt track --select 0`` in a process of its own, its stderr read as it comes."""

    def __init__(self, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "hclt_cli", "track", *args, "--select", "0"],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
        self.lines: list[str] = []
        self._url = threading.Event()
        self.url = ""
        threading.Thread(target=self._read, daemon=True).start()

    def _read(self) -> None:
        assert self.proc.stderr is not None
        for line in self.proc.stderr:
            self.lines.append(line)
            found = URL.search(line)
            if found:
                self.url = found.group(1)
                self._url.set()

    def wait_for_url(self) -> str:
        if not self._url.wait(120):
            pytest.fail(f"no URL printed: {''.join(self.lines)}")
        assert self.url.startswith("http://127.0.0.1:")
        return self.url

    def finish(self) -> int:
        return self.proc.wait(120)

    def stderr(self) -> str:
        return "".join(self.lines)

    def kill(self) -> None:
        if self.proc.poll() is None:
            self.proc.kill()
            self.proc.wait()


def _post(url: str, body: object) -> tuple[int, dict]:
    request = urllib.request.Request(url, json.dumps(body).encode(), {"Content-Type": "application/json"})
    try:
        with urllib.request.urlopen(request, timeout=30) as response:
            return response.status, json.loads(response.read())
    except urllib.error.HTTPError as err:
        return err.code, json.loads(err.read())


def _raw_post(url: str, path: str, length: str, body: bytes) -> tuple[int, dict]:
    """A POST with the Content-Length given as is, the body sent whatever it says."""
    import http.client
    from urllib.parse import urlsplit

    where = urlsplit(url)
    connection = http.client.HTTPConnection(where.hostname, where.port, timeout=30)
    connection.putrequest("POST", path)
    connection.putheader("Content-Length", length)
    connection.endheaders()
    if body:
        connection.send(body)
    response = connection.getresponse()
    return response.status, json.loads(response.read())


def _drag(driver, canvas, start: tuple[float, float], end: tuple[float, float]) -> None:
    """Press, move and release the mouse between two points given in frame pixels."""
    from selenium.webdriver.common.actions.action_builder import ActionBuilder

    rect = driver.execute_script("const r = arguments[0].getBoundingClientRect();"
                                 "return [r.left, r.top, r.width / arguments[0].width];", canvas)
    left, top, scale = rect

    def at(p: tuple[float, float]) -> tuple[int, int]:
        return round(left + p[0] * scale), round(top + p[1] * scale)

    actions = ActionBuilder(driver)
    actions.pointer_action.move_to_location(*at(start)).pointer_down()
    actions.pointer_action.move_to_location(*at(((start[0] + end[0]) / 2, (start[1] + end[1]) / 2)))
    actions.pointer_action.move_to_location(*at(end)).pointer_up()
    actions.perform()


def _open(driver, url: str):
    """Load the page and wait until its canvas holds the first frame (320 px wide):
    ``(wait, canvas)``."""
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    driver.get(url)
    wait = WebDriverWait(driver, 60)
    canvas = driver.find_element(By.ID, "frame")
    wait.until(lambda d: d.execute_script("return arguments[0].width", canvas) == 320)
    return wait, canvas


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """One headless Chromium for this module's tests (starting one takes seconds)."""
    driver = chromium(tmp_path_factory.mktemp("chromium"))
    yield driver
    driver.quit()


def test_an_ipv6_address_is_served_on_an_ipv6_socket():
    """``--select [::1]:PORT`` failed with "Address family not supported": the standard
    library's HTTP server opens IPv4 sockets only. Where this host has no IPv6 loopback the
    one-line refusal is what a user gets."""
    import socket
    from types import SimpleNamespace

    import numpy as np

    from hclt_cli.errors import OutputError
    from hclt_cli.select.server import SelectionServer

    try:
        with socket.socket(socket.AF_INET6) as probe:
            probe.bind(("::1", 0))
    except OSError:
        with pytest.raises(OutputError, match=r"--select \[::1\]:0: cannot serve there"):
            SelectionServer("::1", 0, SimpleNamespace(image=np.zeros((24, 32, 3), np.uint8)), check=lambda *_: None)
        return
    server = SelectionServer("::1", 0, SimpleNamespace(image=np.zeros((24, 32, 3), np.uint8)), check=lambda *_: None)
    try:
        assert re.fullmatch(r"http://\[::1\]:\d+/", server.url), server.url
        with urllib.request.urlopen(server.url + "status", timeout=30) as response:
            assert json.loads(response.read())["width"] == 32
    finally:
        server.close()


def test_two_boxes_drawn_in_the_browser_start_a_two_target_run_whose_end_the_page_shows(tmp_path, sample_dir,
                                                                                         model_dir, browser):
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support import expected_conditions as ready

    out = tmp_path / "run"
    hclt = Hclt(str(sample_dir / "synthetic" / "clip.mp4"), "--out", str(out), "--max-frames", "15", "--no-video")
    driver = browser
    try:
        wait, canvas = _open(driver, hclt.wait_for_url())
        assert driver.execute_script("return arguments[0].getBoundingClientRect().width", canvas) == 320
        _drag(driver, canvas, (166, 153), (210, 185))  # the sample's target, as its ground truth has it
        _drag(driver, canvas, (40, 40), (90, 100))
        _drag(driver, canvas, (300, 10), (300, 11))  # a click, not a box: not added
        assert len(driver.find_elements(By.CSS_SELECTOR, "#boxes li")) == 2
        wait.until(ready.element_to_be_clickable((By.ID, "start"))).click()
        wait.until(lambda d: d.find_element(By.ID, "status").get_attribute("data-phase") == "ended")
        assert "Run ended: --max-frames 15 reached" in driver.find_element(By.ID, "phase").text
        assert len(driver.find_elements(By.CSS_SELECTOR, "#targets tr")) == 2
    finally:
        driver.get("about:blank")
        code = hclt.finish() if hclt.proc.poll() is None else hclt.proc.returncode
        hclt.kill()
    assert code == 0, hclt.stderr()
    with (out / "track.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    first = {int(r["target"]): tuple(float(r[k]) for k in "xywh") for r in rows if r["frame"] == "0"}
    assert first[1] == pytest.approx((166, 153, 44, 32), abs=1.0)
    assert first[2] == pytest.approx((40, 40, 50, 60), abs=1.0)
    assert len(rows) == 2 * 15 and {r["target"] for r in rows} == {"1", "2"}
    report = json.loads((out / "report.json").read_text())
    assert [t["target"] for t in report["targets"]] == [1, 2]
    # the RD, loaded for one target before the boxes were drawn, was loaded again for the group
    assert report["rd_intra_op_threads"] == (os.cpu_count() or 1)


def test_bad_selections_are_refused_with_one_message_and_a_closed_page_ends_the_command(tmp_path, sample_dir,
                                                                                        model_dir, browser):
    from selenium.webdriver.common.by import By

    out = tmp_path / "run"
    hclt = Hclt(str(sample_dir / "synthetic" / "clip.mp4"), "--out", str(out))
    driver = browser
    try:
        url = hclt.wait_for_url()
        _, canvas = _open(driver, url)
        assert driver.find_element(By.ID, "newer").get_attribute("hidden") is not None  # a file: no newer frame
        for boxes, message in (([], "draw at least one box"),
                               ([[10, 10, 0, 20]], "has no area"),
                               ([[10, 10, 20, 20], [400, 300, 20, 20]], "box 2: init box 400,300,20,20 lies "
                                                                        "outside the 320x240 frame"),
                               ([[10, 10, "a", 20]], "box 1: expected 4 numbers")):
            status, answer = _post(url + "start", {"boxes": boxes})
            assert status == 400 and message in answer["error"], answer
            assert len(answer["error"].splitlines()) == 1
        for length, body, status_wanted, message in (("abc", b"{}", 400, "is not a length"),
                                                     ("-1", b"", 400, "is not a length"),
                                                     ("70000", b"x" * 70000, 413, "at most 65536"),
                                                     ("20000", b"[" * 20000, 400, "draw at least one box")):
            status, answer = _raw_post(url, "/start", length, body)  # what no page sends: tracebacks before
            assert status == status_wanted and message in answer["error"], answer
        assert not out.exists()
        driver.get("about:blank")  # the page goes away: its beacon tells hclt
        code = hclt.finish()
    finally:
        hclt.kill()
    assert code == 2
    errors = [line for line in hclt.stderr().splitlines() if line.startswith("hclt: error")]
    assert errors == ["hclt: error: the selection page was closed before the run started; nothing was written"]
    assert "Traceback" not in hclt.stderr()
    assert not out.exists()


def test_for_a_camera_the_page_takes_a_newer_frame_and_the_run_starts_on_it(tmp_path, sample_dir, model_dir,
                                                                             browser):
    """A live MJPEG stream on loopback stands in for the camera: the page shows a frozen
    frame, its button takes a newer one, and the run starts on the frame the box was
    drawn on."""
    import cv2
    from mjpeg_server import MjpegServer, jpegs_of
    from selenium.webdriver.common.by import By

    capture = cv2.VideoCapture(str(sample_dir / "synthetic" / "clip.mp4"))
    frames = []
    while len(frames) < 160:
        ok, frame = capture.read()
        assert ok
        frames.append(frame)
    server = MjpegServer(jpegs_of(frames * 4), fps=30.0)
    out = tmp_path / "run"
    hclt = Hclt(server.url, "--out", str(out), "--max-frames", "5", "--no-video", "--no-mcap")
    driver = browser
    try:
        wait, canvas = _open(driver, hclt.wait_for_url())
        newer = driver.find_element(By.ID, "newer")
        assert newer.is_displayed()
        before = driver.execute_script("return version")
        newer.click()
        wait.until(lambda d: d.execute_script("return version") == before + 1)
        _drag(driver, canvas, (100, 80), (160, 140))
        driver.find_element(By.ID, "start").click()
        wait.until(lambda d: d.find_element(By.ID, "status").get_attribute("data-phase") == "ended")
    finally:
        driver.get("about:blank")
        code = hclt.finish() if hclt.proc.poll() is None else hclt.proc.returncode
        hclt.kill()
        server.close()
    assert code == 0, hclt.stderr()
    with (out / "track.csv").open(newline="") as f:
        rows = list(csv.DictReader(f))
    assert "target" not in rows[0]  # one box: the one-target outputs
    assert tuple(float(rows[0][k]) for k in "xywh") == pytest.approx((100, 80, 60, 60), abs=1.0)
    assert int(rows[0]["frame"]) > 0  # the newer frame, not the stream's first
