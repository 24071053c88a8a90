"""sem_foxglove_bridge on the simulated graph, read by a websocket client that speaks the
Foxglove WebSocket protocol as the Foxglove app does: the channels advertised, a
subscription to each, and messages received on every one (JPEG frames, the column state, the
statuses as logs, the joint states and the model's TCP pose)."""

from __future__ import annotations

import asyncio
import json
import struct
import time

import aiohttp
import pytest
from helpers.servers import readers, url_in_log, wait_until

pytestmark = pytest.mark.graph
# topic -> messages wanted: three of each stream; /statuses logs only a change of a node's
# status (the camera's 'scanning' and the robot's 'idle': two, and no more while they last)
WANTED = {'/sem/image': 3, '/sem/state': 3, '/statuses': 2, '/joint_states': 3,
          '/robot/tcp_pose': 3, '/sem/status': 3}


async def _listen(url: str, seconds: float, done=lambda: None) -> tuple[dict, dict]:
    """(advertised channels by topic, messages received by topic) within ``seconds``, or
    sooner once every wanted topic has what ``WANTED`` asks (then ``done()`` is called,
    still subscribed)."""
    channels: dict[str, dict] = {}
    got: dict[str, list[bytes]] = {}
    subs: dict[int, str] = {}
    async with aiohttp.ClientSession() as s, \
            s.ws_connect(url, protocols=('foxglove.sdk.v1', 'foxglove.websocket.v1')) as ws:
        t_end = time.monotonic() + seconds
        while time.monotonic() < t_end:
            try:
                msg = await asyncio.wait_for(ws.receive(), 0.5)
            except TimeoutError:
                continue
            if msg.type == aiohttp.WSMsgType.TEXT:
                op = json.loads(msg.data)
                if op.get('op') == 'advertise':
                    new = []
                    for ch in op['channels']:
                        channels[ch['topic']] = ch
                        if ch['topic'] in WANTED:
                            sub = len(subs) + 1
                            subs[sub] = ch['topic']
                            new.append({'id': sub, 'channelId': ch['id']})
                    if new:
                        await ws.send_str(json.dumps({'op': 'subscribe', 'subscriptions': new}))
            elif msg.type == aiohttp.WSMsgType.BINARY:
                data = msg.data
                if data[0] == 0x01:                      # message data
                    sub, = struct.unpack_from('<I', data, 1)
                    got.setdefault(subs.get(sub, '?'), []).append(data[13:])
                if all(len(got.get(t, ())) >= n for t, n in WANTED.items()):
                    done()
                    break
            else:
                break
    return channels, got


def test_the_bridge_serves_the_graph_to_a_foxglove_client(graph):
    graph.start_node('sem_camera_node', '-p', 'width:=256', '-p', 'height:=256')
    graph.start_node('robot_driver_node')
    proc = graph.start_node('sem_foxglove_bridge', '-p', 'port:=0')
    url = url_in_log(proc, 'Foxglove WebSocket server: ')
    # discovery: a reader would be seen by now; and the nodes' first statuses (the changes
    # /statuses logs) came before the client, who gets each node's last when it subscribes
    time.sleep(1.0)
    assert readers(graph, 'sem_foxglove_bridge') == [], 'read with no client subscribed'
    seen = []

    def subscribed():
        # the bridge shows the preview where a camera publishes one; it looks again every
        # second, so a bridge that had not yet discovered the camera's preview when the
        # client came (a loaded suite) reads /sem/image for up to a second first
        want = ['/joint_states', '/sem/preview', '/sem/state']
        t_end = time.monotonic() + 5.0
        now = readers(graph, 'sem_foxglove_bridge')
        while now != want and time.monotonic() < t_end:
            time.sleep(0.1)
            now = readers(graph, 'sem_foxglove_bridge')
        seen.append(now)

    channels, got = asyncio.run(_listen(url, 40.0, subscribed))
    counts = {t: len(got.get(t, ())) for t in WANTED}
    print(f'advertised {sorted(channels)}; received {counts}')
    # what a client subscribes to is read while it is, and no longer once it has gone
    assert seen == [['/joint_states', '/sem/preview', '/sem/state']], (seen, counts)
    wait_until(lambda: readers(graph, 'sem_foxglove_bridge') == [], 5,
               'the client gone: nothing read')
    assert channels['/sem/image']['schemaName'] == 'foxglove.CompressedImage'
    assert channels['/robot/tcp_pose']['schemaName'] == 'foxglove.PoseInFrame'
    assert all(counts[t] >= n for t, n in WANTED.items()), counts
    assert any(b'\xff\xd8\xff' in m for m in got['/sem/image'])          # JPEG frames
    state = json.loads(got['/sem/state'][-1])
    assert state['working_distance'] == pytest.approx(9.6e-3) and state['width'] == 256
    status = json.loads(got['/sem/status'][-1])
    assert status['message'] == 'scanning' and 'frames' in status['values']
    assert any(b'scanning' in m for m in got['/statuses'])
