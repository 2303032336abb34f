"""Console cost with 30 drones: CPU of the console process, bytes per browser, drag → verdict.

A synthetic station (this process) serves the API on a Zenoh queryable and publishes the
station's streams for 30 hovering drones: poses at 30 Hz, drones at 10 Hz, status at 5 Hz.
``groundstation console`` runs as its own process against it; two headless Chromium pages
(Debian's chromium, SwiftShader WebGL) connect, each through a loopback relay that counts the
bytes the console sends it (viser's websocket lives in a web worker, out of Playwright's sight).
The first holds control and drags follower 2's gizmo for the whole window: with the real
mouse (default; under SwiftShader a mouse move waits for a frame, about one a second), or with
``--drag-hz HZ`` by the page's own script sending the gizmo's drag messages on the page's
websocket at HZ, as a browser with a GPU does while dragging (viser's client sends at most 20 a
second), which exercises the console's check throttle (``--preview-hz``, 8 a second). The
console's ``--stats`` file gives drag → verdict latencies, measured from the gizmo callback to
the verdict's GUI update flushed to the browsers. The observer's page reports how many distinct
drone positions it held per second, its animation frames per second and its WebGL renderer
(headless Chromium here renders in software: the frame rate is the renderer's, not the
console's). Not pass/fail.

    .venv/bin/python bench/bench_console.py [--seconds 20] [--drones 30] [--drag-hz 20]
"""

from __future__ import annotations

import argparse
import contextlib
import json
import math
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

import numpy as np
import yaml
import zenoh

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from groundstation.bus import api  # noqa: E402
from groundstation.bus.session import hub_config, open_session  # noqa: E402
from tests.console import browser as br  # noqa: E402
from tests.e2e.conftest import free_tcp_port  # noqa: E402

TEAM = "bench"


def mission_text(n: int) -> str:
    """n drones on a 1 m ring around the payload (cables reach it; never validated here)."""
    form = {}
    for k in range(2, n + 1):
        a = 2 * math.pi * (k - 1) / n
        form[k] = [round(1.0 - math.cos(a), 4), round(math.sin(a), 4), 0.0]
    doc = {
        "version": 1, "name": f"bench{n}",
        "team": {"leader": 1, "drones": [{"id": i} for i in range(1, n + 1)],
                 "formation": form, "start": [-1.0, 0.0], "yaw_deg": 0.0},
        "payload": {"mass": 0.1 * n},
        "safety": {"separation": 0.1, "geofence": {"lo": [-4, -4, -0.1], "hi": [4, 4, 4.0]}},
        "plan": [{"type": "takeoff", "name": "takeoff", "altitude": 2.0},
                 {"type": "hold", "name": "hover", "duration": 600},
                 {"type": "land", "name": "land"}],
    }  # fmt: skip
    return yaml.safe_dump(doc, sort_keys=False)


class SynthStation:
    """The API and streams of a station whose n drones hover in formation (module docstring)."""

    def __init__(self, port: int, n: int) -> None:
        import hashlib

        self.n = n
        self.text = mission_text(n)
        self.sha = hashlib.sha256(self.text.encode()).hexdigest()
        doc = yaml.safe_load(self.text)
        self.gammas = {int(k): tuple(v) for k, v in doc["team"]["formation"].items()}
        self.leader = np.array([-1.0, 0.0, 2.0])
        self.session = open_session(hub_config(port))
        self.q = self.session.declare_queryable(api.api_wildcard(TEAM), self._on_query)
        self.t0 = time.monotonic()
        self.decisions = 0
        self._stop = threading.Event()
        self.info = api.MissionInfo(name=f"bench{n}", source="bench.yaml", sha256=self.sha,
                                    size=len(self.text), drones=list(range(1, n + 1)), leader=1,
                                    duration=610.0)  # fmt: skip

    def t(self) -> float:
        return time.monotonic() - self.t0

    def status(self) -> api.TeamStatus:
        g = {i: self.gammas.get(i, (0.0, 0.0, 0.0)) for i in range(1, self.n + 1)}
        t = self.t()
        return api.TeamStatus(team=TEAM, state=api.TeamState.PAUSED, cause="bench", since=0.0,
                              t=t, epoch=1, mission_time=t, plan_time=10.0, plan_rate=0.0,
                              phase="hover", mission=self.info, gammas=g)  # fmt: skip

    def positions(self) -> np.ndarray:
        t = self.t()
        rows = [self.leader + np.array(self.gammas.get(i, (0.0, 0.0, 0.0))) for i in
                range(1, self.n + 1)]  # fmt: skip
        wob = 0.03 * np.array([[math.sin(2 * t + i), math.cos(2 * t + i), 0.0]
                               for i in range(self.n)])  # fmt: skip
        return np.array(rows) + wob

    def drones(self) -> api.DroneStates:
        pos = self.positions()
        ref = pos - 0.01
        ds = [api.DroneStatus(id=i + 1, link="ok", telemetry_age=0.02, pos=tuple(pos[i]),
                              ref_pos=tuple(self.leader + self.gammas.get(i + 1, (0, 0, 0)))
                              if i else tuple(self.leader),
                              d_hat=(0.1, 0.2, -2.0), armed=True, mode=4, fc_link=True,
                              state_fresh=True, controlling=True, supervisor="TRACKING",
                              battery_pct=80, loop_hz=400.0)
              for i in range(self.n)]  # fmt: skip
        del ref
        return api.DroneStates(t=self.t(), drones=ds)

    def poses(self) -> api.PoseFrame:
        pos = self.positions()
        pay = pos.mean(axis=0) - [0.0, 0.0, 0.7]
        bodies = [api.BodyPose(id=i + 1, pos=tuple(pos[i])) for i in range(self.n)]
        return api.PoseFrame(t=self.t(), drones=bodies, payload=api.BodyPose(id=0, pos=tuple(pay)))

    def decide(self, req: api.FormationRequest) -> api.Decision:
        self.decisions += 1
        g = dict(self.gammas)
        g.update({int(k): tuple(v) for k, v in req.gammas.items()})
        g[1] = (0.0, 0.0, 0.0)
        pts = np.array(list(g.values()))
        d = np.linalg.norm(pts[:, None] - pts[None], axis=-1) + np.eye(len(pts)) * 9
        ok = float(d.min()) > 0.1
        pay = self.leader + pts.mean(axis=0) - [0.0, 0.0, 0.7]
        return api.Decision(id=self.decisions, kind="formation", accepted=ok,
                            reasons=[] if ok else [f"drones pass {d.min():.2f} m apart"],
                            t_start=self.t(), t_end=self.t() + req.blend, gammas=g,
                            payload_pos=tuple(pay), tensions=[1.0] * self.n,
                            min_separation=float(d.min()), peak_thrust_fraction=0.5,
                            payload_lift=0.0)  # fmt: skip

    def handle(self, verb: str, payload: bytes) -> api.Reply:
        v = api.Verb(verb)
        raw = json.loads(payload) if payload else {}
        if v is api.Verb.STATUS:
            return api.ok(self.status())
        if v is api.Verb.DRONES:
            return api.ok(self.drones())
        if v is api.Verb.EVENTS:
            return api.ok({"events": []})
        if v.value == "mission":
            return api.ok({"info": self.info.model_dump(mode="json"), "text": self.text})
        if v is api.Verb.REQUEST_FORMATION:
            return api.ok(self.decide(api.FormationRequest.model_validate(raw)))
        return api.error("refused", f"{verb}: not served by the bench station")

    def _on_query(self, query: zenoh.Query) -> None:
        with query:
            verb = str(query.key_expr).rsplit("/", 1)[-1]
            body = query.payload.to_bytes() if query.payload is not None else b""
            rep = self.handle(verb, body)
            query.reply(query.key_expr, rep.model_dump_json().encode())

    def _put(self, stream: api.Stream, body: object) -> None:
        self.session.put(api.stream_key(TEAM, stream), body.model_dump_json().encode())  # type: ignore[attr-defined]

    def run(self) -> None:
        k = 0
        t0 = time.monotonic()
        while not self._stop.is_set():
            self._put(api.Stream.POSES, self.poses())
            if k % 3 == 0:
                self._put(api.Stream.DRONES, self.drones())
            if k % 6 == 0:
                self._put(api.Stream.STATUS, self.status())
            k += 1
            self._stop.wait(max(0.0, t0 + k / 30.0 - time.monotonic()))

    def close(self) -> None:
        self._stop.set()
        self.q.undeclare()
        self.session.close()


class ByteCounter:
    """A loopback TCP relay to the console counting the bytes it sends one browser."""

    def __init__(self, target: int) -> None:
        self.target = target
        self.down = 0
        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(16)
        self.url = f"http://127.0.0.1:{self.sock.getsockname()[1]}"

    def start(self) -> None:
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while True:
            c, _ = self.sock.accept()
            s = socket.create_connection(("127.0.0.1", self.target))
            threading.Thread(target=self._pipe, args=(c, s, False), daemon=True).start()
            threading.Thread(target=self._pipe, args=(s, c, True), daemon=True).start()

    def _pipe(self, a: socket.socket, b: socket.socket, down: bool) -> None:
        try:
            while data := a.recv(65536):
                if down:
                    self.down += len(data)
                b.sendall(data)
        except OSError:
            pass
        finally:
            with contextlib.suppress(OSError):
                b.shutdown(socket.SHUT_WR)


SCRIPTED_DRAG = """async ([name, owner, hz, seconds]) => {
    const send = window.__viserMutable.sendMessage;
    const g = window.__viserSceneTree.getState()[name];
    const p0 = g && g.message.props.position ? Object.values(g.message.props.position)
                                             : [1.0, 0.6, 0.0];
    send({type: 'TransformControlsDragStartMessage', name, owner});
    const t0 = performance.now();
    let k = 0;
    while (performance.now() - t0 < seconds * 1e3) {
        const f = 0.5 + 0.5 * Math.sin(0.35 * k);
        send({type: 'TransformControlsUpdateMessage', name, owner, wxyz: [1, 0, 0, 0],
              position: [1.0 + 0.3 * f, 0.6 + 0.3 * f, p0[2]]});
        k++;
        const next = t0 + k * 1e3 / hz;
        await new Promise(r => setTimeout(r, Math.max(0, next - performance.now())));
    }
    send({type: 'TransformControlsDragEndMessage', name, owner});
    return k;
}"""
"""The page's script drags a gizmo: the messages a dragging browser sends, at ``hz``."""


def cpu_seconds(pid: int) -> float:
    f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--drones", type=int, default=30)
    p.add_argument("--seconds", type=float, default=20.0)
    p.add_argument(
        "--drag-hz",
        type=float,
        default=0.0,
        help="drag by script at this many gizmo updates a second (0: the real mouse)",
    )
    p.add_argument(
        "--preview-hz",
        type=float,
        default=None,
        help="the console's --preview-hz (default: the console's own, 8 checks a second)",
    )
    p.add_argument(
        "--viewport",
        default=f"{br.VIEWPORT['width']}x{br.VIEWPORT['height']}",
        help="the observer page's size WxH (software WebGL's frame rate falls with the pixels)",
    )
    args = p.parse_args(argv)
    w, h = (int(v) for v in args.viewport.lower().split("x"))
    observer_view = {"width": w, "height": h}
    if (why := br.missing()) is not None:
        print(f"cannot run: {why}")
        return 1
    from playwright.sync_api import sync_playwright

    bus, web = free_tcp_port(), free_tcp_port()
    synth = SynthStation(bus, args.drones)
    feeder = threading.Thread(target=synth.run, daemon=True)
    feeder.start()
    tmp = Path(tempfile.mkdtemp(prefix="bench_console_"))
    (tmp / "bench.yaml").write_text(synth.text)
    stats = tmp / "stats.json"
    exe = str(Path(sys.executable).parent / "groundstation")
    con = subprocess.Popen(
        [
            exe,
            "console",
            "--endpoint",
            f"tcp/127.0.0.1:{bus}",
            "--team",
            TEAM,
            "--port",
            str(web),
            "--mission",
            str(tmp / "bench.yaml"),
            "--stats",
            str(stats),
            *([] if args.preview_hz is None else ["--preview-hz", str(args.preview_hz)]),
        ],
        stdout=subprocess.DEVNULL,
        stderr=subprocess.STDOUT,
        cwd=ROOT,
    )
    rows: dict[str, str] = {}
    try:
        br.wait_port(web, 60)
        proxies = [ByteCounter(web), ByteCounter(web)]
        for px in proxies:
            px.start()
        with sync_playwright() as pw:
            b = br.launch(pw)
            p1 = br.open_console(b.new_context(viewport=br.VIEWPORT), proxies[0].url)
            p2 = br.open_console(b.new_context(viewport=observer_view), proxies[1].url)
            t_ready = time.monotonic()
            while br.world_position(p1, "/edit/slot2") is None and time.monotonic() - t_ready < 60:
                time.sleep(0.5)
            time.sleep(3.0)  # settle
            pages_rate = p2.evaluate(
                """async () => { const seen = new Set(); const t0 = performance.now();
                   while (performance.now() - t0 < 3000) {
                     const s = window.__viserSceneTree.getState()['/team/drones'];
                     if (s) seen.add(JSON.stringify(s.message.props.batched_positions['0']));
                     await new Promise(r => setTimeout(r, 5)); }
                   return seen.size / 3; }"""
            )
            renderer = p2.evaluate(
                """() => { const c = document.createElement('canvas');
                   const gl = c.getContext('webgl2') || c.getContext('webgl');
                   if (!gl) return 'no WebGL';
                   const x = gl.getExtension('WEBGL_debug_renderer_info');
                   return x ? gl.getParameter(x.UNMASKED_RENDERER_WEBGL)
                            : gl.getParameter(gl.RENDERER); }"""
            )
            fps = p2.evaluate(
                """() => new Promise(done => { let n = 0; const t0 = performance.now();
                   const f = () => { n++; if (performance.now() - t0 < 3000)
                     requestAnimationFrame(f); else done(n / ((performance.now() - t0) / 1e3)); };
                   requestAnimationFrame(f); })"""
            )
            b0 = [px.down for px in proxies]
            cpu0, w0 = cpu_seconds(con.pid), time.monotonic()
            pts = p1.evaluate(br._PROJECT, ["/edit/slot2", [1.2, 0.9, 0.0]])
            k = 0
            if args.drag_hz > 0:
                owner = (br.node_props(p1, "/edit/slot2") or {}).get("__owner") or ""
                k = p1.evaluate(SCRIPTED_DRAG, ["/edit/slot2", owner, args.drag_hz, args.seconds])
            elif pts is not None:  # the real mouse, back and forth on the xy handle
                (x0, y0), (x1, y1) = pts["from"], pts["to"]
                p1.mouse.move(x0, y0)
                p1.mouse.down()
                while time.monotonic() - w0 < args.seconds:
                    f = 0.5 + 0.5 * math.sin(0.7 * k)
                    p1.mouse.move(x0 + f * (x1 - x0), y0 + f * (y1 - y0) + 8 * math.cos(k))
                    k += 1
                p1.mouse.up()
            dt = time.monotonic() - w0
            cpu = (cpu_seconds(con.pid) - cpu0) / dt
            rates = [(px.down - b0[i]) / dt for i, px in enumerate(proxies)]
            b.close()
        con.terminate()
        con.wait(10)
        st = json.loads(stats.read_text())
        lat, rd = st["drag_to_verdict_ms"], st["redraw_ms"]
        how = f"script at {args.drag_hz:g} Hz" if args.drag_hz > 0 else "the real mouse"
        rows = {
            "drones / scene rate": f"{args.drones} / 30 Hz (poses), 10 Hz drones, 5 Hz status",
            "console CPU (one core = 100 %)": f"{100 * cpu:.1f} %",
            "bytes/s to browser 1 (control, dragging)": f"{rates[0] / 1e3:.1f} kB/s",
            "bytes/s to browser 2 (observer)": f"{rates[1] / 1e3:.1f} kB/s",
            "console checks a second at most (--preview-hz)": (
                "8 (default)" if args.preview_hz is None else f"{args.preview_hz:g}"
            ),
            "gizmo updates while dragging": (
                f"{k} ({how}); formation checks sent {st['formation_checks']}"
            ),
            "drag → verdict (n, p50, p99, max)": (
                f"{lat['n']}, {lat['p50']:.1f} ms, {lat['p99']:.1f} ms, {lat['max']:.1f} ms"
                if lat["n"]
                else "no samples"
            ),
            "redraw (p50, p99)": f"{rd['p50']:.2f} ms, {rd['p99']:.2f} ms",
            "page: distinct drone positions /s": f"{pages_rate:.1f}",
            "page: animation frames /s": f"{fps:.1f}",
            "page: WebGL renderer": str(renderer),
            "page: observer's viewport": args.viewport,
            "load average (1 min)": f"{os.getloadavg()[0]:.2f} on {os.cpu_count()} cores",
        }
    finally:
        if con.poll() is None:
            con.kill()
        synth.close()
    w = max(len(k) for k in rows)
    for key, val in rows.items():
        print(f"{key:<{w}}  {val}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
