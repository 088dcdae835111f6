"""Benchmark: the browser app's latency and the loop it must not disturb (issue 12).

``dsguide serve`` runs in a subprocess; Debian's chromium (Playwright, headless) opens the page,
starts a VSDS trial and moves the mouse around the start at the browser's pointer rate. Measured
in the same run:

- **mouse event to rendered force**: from the pointer event that sends a handle position to the
  first frame drawn with a server state that has applied it (the page's clock; includes the
  websocket both ways, the server's frame period of 1/60 s and the browser's frame);
- **websocket round trip**: a ``ping`` answered by a ``pong``, 20 per second;
- **the loop while a client is connected**: the trial's loop lateness p50/p99/max and overruns,
  from the server, beside the same loop run alone in this process (the peer) as a ratio.

Run: ``python benchmarks/bench_app.py [--quick]``; writes ``benchmarks/results/bench_app.json``.
Needs the extra ``app``, playwright and chromium (``apt-get install chromium``).
"""

from __future__ import annotations

import argparse
import json
import math
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import time
import urllib.request

import numpy as np

from _timing import machine_info, save
from dsguide import VSDS, backend
from dsguide.app.session import HAND_DAMPING, HAND_STIFFNESS
from dsguide.learning import learn
from dsguide.rt import SHARED_SPIN_SECONDS, make_loop
from dsguide.scene import default_scene
from dsguide.teleop import MasterDevice


def pct(a, q):
    return float(np.percentile(np.asarray(a, dtype=float), q)) if len(a) else math.nan


def alone(seconds: float) -> dict:
    """The same loop (VSDS at the device rate, a handle held) with no server and no browser."""
    scene = default_scene()
    model = learn(attractor=scene.goal).model
    v = VSDS(model, scene.mapping())
    dev = MasterDevice(2, workspace=[math.inf, math.inf])
    dev.reset(v.mapping.x_m0)
    v.reset(v.mapping.x_m0, 0.0)
    loop = make_loop(v, dev, scene.device["rate"], spin=SHARED_SPIN_SECONDS)  # as the app's loop
    loop.set_hand(v.mapping.x_m0, HAND_STIFFNESS, HAND_DAMPING)
    with loop:
        time.sleep(seconds)
    return loop.timing()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a short run")
    args = ap.parse_args()
    seconds = 4.0 if args.quick else 30.0
    from playwright.sync_api import sync_playwright

    chromium = shutil.which("chromium") or "/usr/bin/chromium"
    res: dict = {"machine": machine_info(), "backend": backend(), "seconds": seconds}
    with tempfile.TemporaryDirectory() as tmp:
        proc = subprocess.Popen(
            [sys.executable, "-m", "dsguide", "serve", "--port", "0", "--out", tmp], stderr=subprocess.PIPE, text=True
        )
        try:
            url = None
            while url is None:
                line = proc.stderr.readline()
                if not line and proc.poll() is not None:
                    raise SystemExit("dsguide serve did not start")
                m = re.search(r"open (http://\S+/)", line)
                url = m.group(1) if m else None
            with sync_playwright() as p:
                browser = p.chromium.launch(executable_path=chromium, args=["--no-sandbox", "--disable-gpu"])
                page = browser.new_page(viewport={"width": 1400, "height": 820})
                page.goto(url)
                page.wait_for_function("window.dsguide && window.dsguide.guidance && window.dsguide.hello")
                page.click("#btn-start")
                page.wait_for_function("window.dsguide.state && window.dsguide.state.trial")
                page.evaluate("setInterval(() => window.dsguide.send({type: 'ping', t: performance.now()}), 50)")
                start = page.evaluate("window.dsguide.scene.starts.default")
                c = np.asarray(start) + [0.03, 0.03]
                page.evaluate("window.dsguide.latencies.length = 0; window.dsguide.rtts.length = 0")
                page.mouse.move(*page.evaluate("(p) => window.dsguide.toScreen(p)", start))  # the trial begins when the
                page.mouse.down()  # hand takes the handle: press on the robot, then move to the circle
                page.mouse.move(*page.evaluate("(p) => window.dsguide.toScreen(p)", c.tolist()), steps=10)
                page.wait_for_function("!window.dsguide.state.trial.waiting")
                t0 = time.time()
                k = 0
                while time.time() - t0 < seconds:  # a 2 cm circle at 0.5 Hz, a pointer event every ~8 ms
                    a = 2 * math.pi * 0.5 * (time.time() - t0)
                    p_ = c + 0.02 * np.array([math.cos(a), math.sin(a)])
                    page.mouse.move(*page.evaluate("(p) => window.dsguide.toScreen(p)", p_.tolist()))
                    k += 1
                with urllib.request.urlopen(url + "api/status", timeout=5) as r:
                    status = json.loads(r.read())
                page.mouse.up()
                lat = page.evaluate("window.dsguide.latencies")
                rtt = page.evaluate("window.dsguide.rtts")
                browser.close()
        finally:
            proc.send_signal(signal.SIGINT)
            proc.wait(20)
    loop = status.get("loop", {})
    res["pointer_events"] = k
    res["mouse_to_rendered_force_ms"] = {
        "n": len(lat),
        "p50": pct(lat, 50),
        "p99": pct(lat, 99),
        "max": max(lat) if lat else math.nan,
    }
    res["websocket_round_trip_ms"] = {"n": len(rtt), "p50": pct(rtt, 50), "p99": pct(rtt, 99)}
    res["loop_with_client"] = loop
    res["loop_alone"] = alone(min(seconds, 10.0))
    la = res["loop_alone"]
    res["ratio_p99_lateness_connected_over_alone"] = loop.get("lateness_p99_s", math.nan) / max(
        la.get("lateness_p99_s", math.nan), 1e-9
    )
    m, w = res["mouse_to_rendered_force_ms"], res["websocket_round_trip_ms"]
    print(f"mouse event -> rendered force: p50 {m['p50']:.1f} ms, p99 {m['p99']:.1f} ms (n = {m['n']})")
    print(f"websocket round trip: p50 {w['p50']:.2f} ms, p99 {w['p99']:.2f} ms (n = {w['n']})")
    us = {k: 1e6 * loop.get(f"lateness_{k}_s", math.nan) for k in ("p50", "p99", "max")}
    print(
        f"loop ({loop.get('type')}) with a client: {loop.get('ticks')} ticks, lateness p50 {us['p50']:.1f} us, "
        f"p99 {us['p99']:.1f} us, max {us['max'] / 1e3:.2f} ms, {loop.get('overruns')} overruns; "
        f"alone: p99 {1e6 * la.get('lateness_p99_s', math.nan):.1f} us, {la.get('overruns')} overruns"
    )
    res["goals"] = {
        "mouse_to_rendered_force_p50_ms": {"goal": 50.0, "value": m["p50"], "met": m["p50"] <= 50.0},
        "loop_overrun_share_with_client": {
            "goal": 0.01,
            "value": loop.get("overruns", 0) / max(loop.get("ticks", 1), 1),
            "met": loop.get("overruns", 0) / max(loop.get("ticks", 1), 1) <= 0.01,
        },
    }
    print("wrote", save("bench_app", res))


if __name__ == "__main__":
    main()
