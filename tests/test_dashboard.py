"""sem_dashboard, the lab page: its ROS-free parts (scale bar, frames, curves, the web server
with a websocket client), then the node on the simulated graph (frames reach the page, a
button runs an autofocus, a click moves the servo target), then a real browser (headless
Chromium driven by selenium; skipped, saying why, where either is not installed)."""

from __future__ import annotations

import asyncio
import math
import shutil
import time
from pathlib import Path

import aiohttp
import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from geometry_msgs.msg import PointStamped
from helpers.servers import Page, readers, url_in_log, wait_until
from sensor_msgs.msg import JointState

from sem_core.image import scale_bar
from sem_dashboard.server import STATIC, PageServer
from sem_dashboard.view import Board, encode_frame

ROOT = Path(__file__).resolve().parents[1]


def test_the_scale_bar_is_a_round_length_about_a_fifth_of_the_frame():
    bar = scale_bar(68.24e-9, 512)                 # the default scene: ×8300, 512²
    assert bar['label'] == '5 µm' and bar['length'] == pytest.approx(5e-6)
    assert bar['pixels'] == pytest.approx(5e-6 / 68.24e-9)
    assert scale_bar(1e-9, 256)['label'] == '50 nm'
    assert scale_bar(2e-6, 1000)['label'] == '200 µm'
    assert scale_bar(math.nan, 512) is None and scale_bar(0.0, 512) is None


def test_frames_are_downscaled_jpegs_and_16_bit_frames_stretched():
    import cv2
    rng = np.random.default_rng(0)
    big = rng.integers(1000, 3000, (1024, 768), dtype=np.uint16)
    jpeg, factor = encode_frame(big, 512)
    img = cv2.imdecode(np.frombuffer(jpeg, np.uint8), cv2.IMREAD_GRAYSCALE)
    assert img.shape == (512, 384) and factor == 0.5
    assert img.max() > 200 and img.min() < 50         # stretched over 8 bits
    small = np.full((100, 120), 7, np.uint8)
    jpeg, factor = encode_frame(small, 512)
    assert factor == 1.0
    with pytest.raises(ValueError):
        encode_frame(np.zeros((4, 4, 3), np.uint8))


def _image(w: int, h: int, t: int):

    from sem_ros.conversions import image_msg, to_stamp
    return image_msg(np.zeros((h, w), np.uint8), 'mono8', to_stamp(t), 'sem_image')


def _state(w: int, h: int, t: int) -> JointState:
    from sem_ros.conversions import to_stamp
    msg = JointState(name=['pixel_size', 'width', 'height'], position=[1e-8, w, h])
    msg.header.stamp = to_stamp(t)
    return msg


def test_a_viewer_pairs_binned_previews_with_the_frames_state():
    from sem_ros.frames import FrameSync
    got, warned = [], []
    sync = FrameSync(got.append, lambda kind, text: warned.append(text),
                     required=('pixel_size',), binned=True)
    sync.state(_state(512, 384, 1))
    sync.image(_image(170, 128, 1))             # 512 × 384 binned by 3
    assert [f.binning for f in got] == [3] and not warned
    sync.state(_state(512, 384, 2))
    sync.image(_image(200, 128, 2))             # no whole factor gives it
    assert len(got) == 1 and 'binned by a whole factor' in warned[-1]
    plain = FrameSync(got.append, lambda kind, text: warned.append(text),
                      required=('pixel_size',))
    plain.state(_state(512, 384, 3))
    plain.image(_image(256, 192, 3))            # the frames themselves: their size only
    assert len(got) == 1 and '256×192 frame whose state says 512×384' in warned[-1]


def test_a_viewer_sends_a_preview_at_once_and_a_frame_on_its_timer():
    from types import SimpleNamespace

    from sem_dashboard.viewer import FramePacer

    class Node:
        def create_timer(self, period, callback, clock=None):
            self.tick = callback

    node, source, sent = Node(), SimpleNamespace(on_preview=True), []
    pacer = FramePacer(node, 10.0, source, sent.append)
    pacer.arrived('p1')
    pacer.arrived('p2')                 # 0.1 s not over: dropped, the next one comes soon
    node.tick()
    assert sent == ['p1']
    source.on_preview = False           # frames of sem/image: the newest, on the timer
    pacer.arrived('f1')
    pacer.arrived('f2')
    assert sent == ['p1']
    node.tick()
    node.tick()
    assert sent == ['p1', 'f2']


def test_the_board_keeps_statuses_and_starts_a_curve_per_job():
    b = Board()
    b.clock(0.0)                                      # a clock not started: no origin
    assert b.t0 is None
    b.clock(100.0)
    v = {'job': '1', 'working_distance': '0.0096', 'sharpness': '2.5'}
    assert b.status('/autofocus/status', 'af', 'ok', 'running', v, 100.5) == ['autofocus']
    b.status('/autofocus/status', 'af', 'ok', 'running', dict(v, sharpness='nan'), 101.0)
    assert len(b.curves['autofocus'].points) == 1     # the NaN sample is not drawn
    b.status('/autofocus/status', 'af', 'ok', 'running', dict(v, job='2'), 102.0)
    assert b.curves['autofocus'].job == '2' and len(b.curves['autofocus'].points) == 1
    b.status('/visual_servo/status', 'vs', 'ok', 'servoing', {'error_px': '3.5'}, 103.0)
    assert b.curves['servo'].points[-1] == (3.0, 3.5)  # time from the first frame
    assert b.statuses['/visual_servo/status']['message'] == 'servoing'


def test_the_server_keeps_the_last_of_each_kind_for_a_late_page_and_takes_commands():
    got = []
    server = PageServer('127.0.0.1', 0, lambda client, cmd: got.append((client, cmd)))
    server.start()
    try:
        server.send({'type': 'status', 'topic': '/a/status', 'message': 'converged',
                     'values': {'result': math.nan}}, key='status:/a')
        server.send_frame({'number': 1, 'factor': 1.0}, b'\xff\xd8jpeg')
        page = Page(f'ws://127.0.0.1:{server.port}/ws')       # opened after both
        try:
            st = page.wait(lambda m: m['type'] == 'status', 5, 'the kept status')
            assert st['message'] == 'converged' and st['values']['result'] is None  # NaN
            page.wait(lambda m: m['type'] == 'frame', 5, 'the kept frame')
            t_end = time.monotonic() + 5
            while not page.frames:
                assert time.monotonic() < t_end
                time.sleep(0.02)
            assert page.frames[0][1] == b'\xff\xd8jpeg'
            page.send('autofocus_run', method='model')
            t_end = time.monotonic() + 5
            while not got:
                assert time.monotonic() < t_end
                time.sleep(0.02)
            client, cmd = got[0]
            assert cmd == {'id': 1, 'cmd': 'autofocus_run', 'args': {'method': 'model'}}
            server.reply(client, {'id': 1, 'ok': True, 'message': 'started'})
            assert page.reply(1, 5)['message'] == 'started'
            asyncio.run_coroutine_threadsafe(page._ws.send_str('not json'),
                                             page._loop).result(5)
            bad = page.wait(lambda m: m['type'] == 'reply' and m['id'] is None, 5)
            assert not bad['ok'] and 'not a command' in bad['message']
        finally:
            page.close()

        async def fetch(path):
            async with aiohttp.ClientSession() as s, \
                    s.get(f'http://127.0.0.1:{server.port}{path}') as r:
                return r.status, await r.text()
        status, html = asyncio.run(fetch('/'))
        assert status == 200 and 'SEM lab page' in html
        assert asyncio.run(fetch('/static/app.js'))[0] == 200
    finally:
        server.stop()
    # the page fetches nothing from elsewhere
    for f in STATIC.iterdir():
        text = f.read_text()
        assert 'http://' not in text and 'https://' not in text, f


@pytest.mark.graph
def test_a_busy_port_stops_the_start_with_one_line(graph):
    """The lab page on a port another holds: exit 2 naming it (no traceback)."""
    import socket
    s = socket.socket()
    s.bind(('127.0.0.1', 0))
    s.listen()
    port = s.getsockname()[1]
    try:
        proc = graph.start_node('sem_dashboard', '-p', f'port:={port}')
        assert proc.wait(30) == 2
        assert f'cannot serve on 127.0.0.1:{port}' in proc.log_text(), proc.log_text()
        assert 'Traceback' not in proc.log_text()
    finally:
        s.close()


def _dashboard(graph, *extra):
    """The camera (the default scene, 512²), the autofocus node and the page on a free port;
    (page URL, its process)."""
    graph.start_node('sem_camera_node', *extra)
    graph.start_node('autofocus_node')
    proc = graph.start_node('sem_dashboard', '-p', 'port:=0')
    return url_in_log(proc, 'the lab page: '), proc


@pytest.mark.graph
def test_the_page_shows_frames_and_runs_an_autofocus_on_the_simulated_graph(graph):
    """Frames reach a page with their scale bar and column state; the page's autofocus
    command is answered by the node's own service and the run's outcome and curve follow;
    a command the graph cannot serve is refused saying why; a click on the image publishes
    the servo target in frame pixels, and one outside the frame is refused."""
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    state = graph.probe.subscribe('/sem/state', JointState)
    target = graph.probe.subscribe('/visual_servo/target', PointStamped)
    url, proc = _dashboard(graph, '-p', 'working_distance:=9.9e-3',
                           '-p', 'preview_max_side:=256')
    status.wait(timeout=30)
    time.sleep(1.0)                       # discovery: a reader would be seen by now
    assert readers(graph, 'sem_dashboard') == [], 'frames read with no page open'
    page = Page(url.replace('http://', 'ws://') + 'ws')
    try:
        # the camera's preview, binned by 2: the overlays still in the frame's pixels
        first = page.wait(lambda m: m['type'] == 'frame' and m['factor'] == 0.5, 30,
                          'a frame of the preview')
        assert 'showing /sem/preview' in proc.log_text()
        assert first['width'] == 512 and first['scale_bar']['label'] == '5 µm', first
        assert first['state']['working_distance'] == pytest.approx(9.9e-3)
        state.wait(timeout=10)
        n = page.send('autofocus_run', method='model')
        r = page.reply(n)
        assert r['ok'] and 'started' in r['message'], r
        def outcome(m):
            return (m['type'] == 'status' and m['topic'] == '/autofocus/status'
                    and (m['message'] == 'converged' or m['message'].startswith('failed')))
        done = page.wait(outcome, 90, 'the autofocus outcome')
        assert done['message'] == 'converged', done
        curve = page.wait(lambda m: m['type'] == 'curve' and m['name'] == 'autofocus'
                          and len(m['points']) >= 3, 10, 'the autofocus curve')
        r = page.reply(page.send('robot_stop'), 20)
        assert not r['ok'] and '/robot/stop is not served' in r['message'], r
        r = page.reply(page.send('servo_target', u=100.5, v=200.0))
        assert r['ok'], r
        t = target.wait(timeout=10)
        assert (t.point.x, t.point.y) == (100.5, 200.0)
        r = page.reply(page.send('servo_target', u=600.0, v=10.0))
        assert not r['ok'] and 'outside the frame' in r['message'], r
        print(f'{len(page.frames)} frames; autofocus {done["values"].get("frames")} frames; '
              f'curve {len(curve["points"])} points')
        assert readers(graph, 'sem_dashboard') == ['/sem/preview', '/sem/state',
                                                   '/visual_servo/object']
    finally:
        page.close()
    wait_until(lambda: readers(graph, 'sem_dashboard') == [], 5, 'the page closed: '
               'the frames no longer read')


def _browser():
    """(chromium, chromedriver) paths, or a skip saying what is missing."""
    try:
        import selenium  # noqa: F401
    except ImportError:
        pytest.skip('selenium is not installed (requirements-dev.txt: scripts/setup.sh --dev)')
    chromium = shutil.which('chromium') or shutil.which('chromium-browser')
    driver = shutil.which('chromedriver') or shutil.which('chromium-driver')
    if not chromium or not driver:
        pytest.skip('no headless Chromium here: Debian\'s chromium and chromium-driver '
                    '(apt-get install chromium chromium-driver; scripts/setup.sh --dev installs '
                    'them where it may)')
    return chromium, driver


@pytest.mark.graph
def test_the_page_in_a_real_browser(graph, tmp_path):
    """Headless Chromium loads the page against the simulated graph: frames update on the
    canvas, the Autofocus button's run ends converged in the status table, its curve is
    drawn, a click on the image moves the servo target; screenshots in the test's output."""
    chromium, driver = _browser()
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait
    status = graph.probe.subscribe('/autofocus/status', DiagnosticStatus, latched=True)
    target = graph.probe.subscribe('/visual_servo/target', PointStamped)
    url, _ = _dashboard(graph, '-p', 'working_distance:=9.9e-3')
    status.wait(timeout=30)
    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for arg in ('--headless=new', '--no-sandbox', '--disable-gpu', '--disable-dev-shm-usage',
                '--window-size=1400,1000'):
        opts.add_argument(arg)
    browser = webdriver.Chrome(service=Service(driver), options=opts)
    try:
        browser.get(url)
        wait = WebDriverWait(browser, 60, poll_frequency=0.1)
        canvas = browser.find_element(By.ID, 'image')
        wait.until(lambda b: int(canvas.get_attribute('data-frames') or 0) >= 3)
        n0 = int(canvas.get_attribute('data-frames'))
        wait.until(lambda b: int(canvas.get_attribute('data-frames')) >= n0 + 5)
        browser.save_screenshot(str(tmp_path / 'page_live.png'))
        browser.find_element(By.ID, 'autofocus-run').click()
        row = '#status-_autofocus_status'
        def ended(b):
            text = b.find_element(By.CSS_SELECTOR, row).get_attribute('data-message') or ''
            return text == 'converged' or text.startswith('failed')
        wait.until(lambda b: b.find_elements(By.CSS_SELECTOR, row) and ended(b))
        msg = browser.find_element(By.CSS_SELECTOR, row).get_attribute('data-message')
        assert msg == 'converged', msg
        replies = browser.find_element(By.ID, 'replies').text
        assert 'autofocus_run: model started' in replies, replies
        wait.until(lambda b: int(b.find_element(By.ID, 'plot-autofocus').get_attribute(
            'data-points') or 0) >= 3)
        browser.save_screenshot(str(tmp_path / 'page_autofocus.png'))
        # a click 100 px right of and 50 px below the canvas' centre (the frame is shown 1:1)
        from selenium.webdriver.common.action_chains import ActionChains
        ActionChains(browser).move_to_element_with_offset(canvas, 100, 50).click().perform()
        t = target.wait(timeout=20)
        print(f'target from the click: ({t.point.x:.1f}, {t.point.y:.1f}) px')
        assert abs(t.point.x - 356) <= 3 and abs(t.point.y - 306) <= 3
        wait.until(lambda b: 'servo_target: target sent' in b.find_element(
            By.ID, 'replies').text)
        browser.save_screenshot(str(tmp_path / 'page_target.png'))
        print(f'screenshots in {tmp_path}')
    finally:
        browser.quit()
