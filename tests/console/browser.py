"""Driving the console in Debian's chromium with Playwright (the browser tests and the bench).

Scene state is read in the page, never from pixels: viser's client exposes its scene tree
(``window.__viserSceneTree``: every node's last message and props) and its three.js objects
(``window.__viserMutable``: camera, canvas, ``nodeRefFromName``) for end-to-end tests. A gizmo
is dragged with the real mouse: the point to press is the gizmo's xy-plane handle projected
through the page's own camera, the point to release is the same handle moved to the wanted γ.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
import urllib.request
import warnings
from pathlib import Path
from typing import Any

CHROMIUM = os.environ.get("CHROMIUM", "/usr/bin/chromium")
ARGS = ["--no-sandbox", "--use-angle=swiftshader", "--enable-unsafe-swiftshader",
        "--disable-dev-shm-usage"]  # fmt: skip
VIEWPORT = {"width": 1400, "height": 900}
OUT = Path(__file__).resolve().parents[2] / "out" / "console"


def missing() -> str | None:
    """Why the browser tests cannot run here (None: they can)."""
    try:
        import playwright.sync_api  # noqa: F401
    except ImportError:
        return "playwright is not installed (pip install -e '.[test]')"
    if not (Path(CHROMIUM).exists() or shutil.which(CHROMIUM)):
        return f"no chromium at {CHROMIUM} (apt-get install -y chromium)"
    return None


def launch(pw: Any, nice: int = 15) -> Any:
    """Headless chromium at a low CPU priority. SwiftShader renders on the CPU, and on two cores
    a browser at full priority starves the SITL's real-time loop: its mocap stream stalls, the
    flight controllers' EKF failsafe (navigation stale 1.3 s) lands the team. Chromium raises
    its GPU process's priority by itself where it may (root), so the wrapper also drops
    CAP_SYS_NICE (``setpriv``) before ``nice -n NICE chromium``, and keeps the browser on one
    core (``taskset``)."""
    exe = CHROMIUM
    if nice:
        drop = "setpriv --bounding-set -sys_nice --inh-caps -sys_nice " if shutil.which(
            "setpriv") else ""  # fmt: skip
        cpus = os.sched_getaffinity(0)
        pin = f"taskset -c {max(cpus)} " if len(cpus) > 1 and shutil.which("taskset") else ""
        wrapper = Path(tempfile.gettempdir()) / f"gs-chromium-nice{nice}.sh"
        wrapper.write_text(f'#!/bin/sh\nexec {pin}{drop}nice -n {nice} "{CHROMIUM}" "$@"\n')
        wrapper.chmod(0o755)
        exe = str(wrapper)
    return pw.chromium.launch(executable_path=exe, args=ARGS, headless=True)


def wait_port(port: int, timeout: float = 60.0) -> None:
    """Until the console answers HTTP on 127.0.0.1:``port``."""
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/", timeout=2) as r:
                if r.status == 200:
                    return
        except OSError:
            pass
        time.sleep(0.3)
    raise TimeoutError(f"nothing answers on 127.0.0.1:{port} after {timeout:g} s")


def open_console(context: Any, url: str, timeout_ms: float = 90_000) -> Any:
    """A page on the console, once viser's "Connecting..." is gone and the panel is built."""
    page = context.new_page()
    page.goto(url)
    page.wait_for_selector("text=Connecting...", state="detached", timeout=timeout_ms)
    page.wait_for_selector("text=LAND ALL", timeout=timeout_ms)
    return page


def node_props(page: Any, name: str) -> dict[str, Any] | None:
    """The props of scene node ``name`` as the page holds them (None if absent)."""
    return page.evaluate(
        """(name) => {
            const st = window.__viserSceneTree.getState()[name];
            if (!st) return null;
            const p = st.message.props, out = {};
            for (const [k, v] of Object.entries(p)) {
                out[k] = (v && typeof v === 'object' && !Array.isArray(v) && v.length === undefined
                          && Object.keys(v).every(x => /^[0-9]+$/.test(x)))
                    ? Object.values(v) : v;
            }
            out.__visible = st.effectiveVisibility ?? st.visibility;
            out.__owner = st.message.owner;
            return out;
        }""",
        name,
    )


def batched_positions(page: Any, name: str) -> list[list[float]]:
    p = node_props(page, name)
    if p is None:
        return []
    flat = [float(x) for x in p["batched_positions"]]
    return [flat[k : k + 3] for k in range(0, len(flat), 3)]


def world_position(page: Any, name: str) -> list[float] | None:
    """A node's position as the page draws it (the scene's own frame, z up)."""
    return page.evaluate(
        """(name) => {
            const o = window.__viserMutable.nodeRefFromName[name];
            if (!o) return null;
            return [o.position.x, o.position.y, o.position.z];
        }""",
        name,
    )


_PROJECT = """([name, target]) => {
    const m = window.__viserMutable;
    const root = m.nodeRefFromName[name];
    if (!root) return null;
    root.updateWorldMatrix(true, true);
    let plane = null;
    root.traverse(c => {
        if (!plane && c.isMesh && c.geometry.type === 'PlaneGeometry') plane = c;
    });
    if (!plane) return null;
    const V = root.position.constructor;
    const o = new V(), p = new V();
    root.getWorldPosition(o);
    plane.getWorldPosition(p);
    const t = new V(target[0], target[1], target[2]);
    root.parent.localToWorld(t);
    t.add(p.clone().sub(o));
    const r = m.canvas.getBoundingClientRect();
    const px = v => {
        const q = v.clone().project(m.camera);
        return [r.left + (q.x + 1) / 2 * r.width, r.top + (1 - q.y) / 2 * r.height];
    };
    return {from: px(p), to: px(t)};
}"""


def drag_gizmo(page: Any, name: str, gamma: tuple[float, float, float], steps: int = 6) -> None:
    """Press the gizmo's xy handle, move it to where γ puts it, release (the real mouse)."""
    pts = page.evaluate(_PROJECT, [name, list(gamma)])
    if pts is None:
        raise AssertionError(f"no gizmo {name} in the page")
    (x0, y0), (x1, y1) = pts["from"], pts["to"]
    page.mouse.move(x0, y0)
    page.mouse.down()
    for k in range(1, steps + 1):
        f = k / steps
        page.mouse.move(x0 + f * (x1 - x0), y0 + f * (y1 - y0))
    page.mouse.up()


SOFTWARE_NOTICE = "Software WebGL rendering detected"
"""viser's own notification under SwiftShader (covers the scene's corner in every screenshot)."""


def shot(page: Any, name: str) -> Path:
    """A screenshot of the page to ``out/console/NAME.png``, without viser's software-WebGL
    notice (the console's own notifications stay)."""
    page.evaluate(
        """(text) => document.querySelectorAll('.mantine-Notification-root').forEach(n => {
            if (n.innerText.includes(text)) n.style.display = 'none'; })""",
        SOFTWARE_NOTICE,
    )
    OUT.mkdir(parents=True, exist_ok=True)
    path = OUT / f"{name}.png"
    try:
        page.screenshot(path=str(path), timeout=90_000)
    except Exception as e:  # playwright's TimeoutError: a software-rendered frame under load
        # The screenshot documents the step; the step's own assertions are the test. CI once
        # timed out at 30 s on a loaded 2-core host (SwiftShader renders ~1 frame/s there).
        warnings.warn(f"screenshot {name} not taken: {type(e).__name__}: {e}", stacklevel=2)
    return path
