"""The attacker of tests/test_reliability_attack.py (no tests here).

``ATTACKER`` runs in a process of its own (``python -c ATTACKER host port config-json``), as
a hostile client would, so that its work is not counted as the daemon's. Each part runs
until the test writes a line to its stdin; it then prints its figures as one JSON line:

- ``idle``: TCP connections that send half a request's headers and never finish them; one the
  server closes is opened again after ``reopen_s`` (the attacker keeps up the pressure).
- ``watchers``: websocket clients that subscribe to every topic and read; refused or closed,
  they try again after a second.
- ``batchers``: websocket clients that send JSON-RPC batches of ``batch`` ``state.get``, as
  fast as the connection takes them; half with a foreign ``Origin`` (a page on another
  site), half without (a local program). Replies are read and counted, not parsed.

Every loop is bounded by the stop line and by ``max_s``.
"""

from __future__ import annotations

ATTACKER = r"""
import asyncio, json, resource, sys, time
import aiohttp

host, port, cfg = sys.argv[1], int(sys.argv[2]), json.loads(sys.argv[3])
soft, hard = resource.getrlimit(resource.RLIMIT_NOFILE)
resource.setrlimit(resource.RLIMIT_NOFILE, (hard, hard))
url = f"http://{host}:{port}/api/v1/ws"
stats = {"idle_open": 0, "idle_open_max": 0, "idle_closed_by_server": 0, "idle_connect_failed": 0,
         "ws_opened": 0, "ws_refused": {}, "ws_errors": 0, "batches_sent": 0,
         "batch_replies": 0, "batch_reply_bytes": 0, "watcher_messages": 0}
stop = asyncio.Event()
deadline = time.monotonic() + cfg["max_s"]

def going():
    return not stop.is_set() and time.monotonic() < deadline

async def idle():
    while going():
        try:
            reader, writer = await asyncio.wait_for(asyncio.open_connection(host, port), 5)
        except (OSError, asyncio.TimeoutError):
            stats["idle_connect_failed"] += 1
            await asyncio.sleep(cfg["reopen_s"])
            continue
        writer.write(b"GET /api/v1/state HTTP/1.1\r\nHost: 127.0.0.1\r\nX-Slow: 1")
        stats["idle_open"] += 1
        stats["idle_open_max"] = max(stats["idle_open_max"], stats["idle_open"])
        try:
            while going():
                try:
                    if not await asyncio.wait_for(reader.read(4096), 0.5):
                        stats["idle_closed_by_server"] += 1
                        break
                except asyncio.TimeoutError:
                    continue
        except OSError:
            stats["idle_closed_by_server"] += 1
        finally:
            stats["idle_open"] -= 1
            writer.transport.abort()
        await asyncio.sleep(cfg["reopen_s"])

def refused(status):
    stats["ws_refused"][str(status)] = stats["ws_refused"].get(str(status), 0) + 1

async def watcher(session):
    while going():
        try:
            async with session.ws_connect(url, heartbeat=None, max_msg_size=0) as ws:
                stats["ws_opened"] += 1
                await ws.send_json({"jsonrpc": "2.0", "id": 1, "method": "subscribe",
                                    "params": {"topics": ["state", "grasp", "events"]}})
                while going():
                    try:
                        msg = await ws.receive(timeout=0.5)
                    except asyncio.TimeoutError:
                        continue
                    if msg.type != aiohttp.WSMsgType.TEXT:
                        break
                    stats["watcher_messages"] += 1
        except aiohttp.WSServerHandshakeError as e:
            refused(e.status)
        except Exception:
            stats["ws_errors"] += 1
        await asyncio.sleep(1.0)

async def batcher(session, i):
    headers = {"Origin": "http://evil.example"} if i % 2 else {}
    batch = json.dumps([{"jsonrpc": "2.0", "id": k, "method": "state.get"}
                        for k in range(cfg["batch"])])
    while going():
        try:
            async with session.ws_connect(url, headers=headers, heartbeat=None,
                                          max_msg_size=0) as ws:
                stats["ws_opened"] += 1

                async def read():
                    async for msg in ws:
                        stats["batch_replies"] += 1
                        stats["batch_reply_bytes"] += len(msg.data or "")

                reading = asyncio.create_task(read())
                try:
                    while going() and not ws.closed:
                        await asyncio.wait_for(ws.send_str(batch), 1.0)
                        stats["batches_sent"] += 1
                        await asyncio.sleep(0)
                finally:
                    reading.cancel()
        except aiohttp.WSServerHandshakeError as e:
            refused(e.status)
        except Exception:
            stats["ws_errors"] += 1
        await asyncio.sleep(1.0)

async def main():
    connector = aiohttp.TCPConnector(limit=0)
    async with aiohttp.ClientSession(connector=connector) as session:
        tasks = [asyncio.create_task(batcher(session, i)) for i in range(cfg["batchers"])]
        await asyncio.sleep(0.5)
        tasks += [asyncio.create_task(idle()) for _ in range(cfg["idle"])]
        tasks += [asyncio.create_task(watcher(session)) for _ in range(cfg["watchers"])]
        await asyncio.sleep(cfg["ramp_s"])
        print("ready", json.dumps(stats), flush=True)
        await asyncio.get_running_loop().run_in_executor(None, sys.stdin.readline)
        stop.set()
        await asyncio.wait(tasks, timeout=5)
    print(json.dumps(stats), flush=True)

asyncio.run(main())
"""
