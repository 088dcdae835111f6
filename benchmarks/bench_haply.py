"""Benchmark: the command/state exchange with a Haply Inverse Service at 1 kHz, dsguide vs Isaac Lab's pattern.

The service is the test suite's mock (``tests/mock_inverse_service.py``: the vendor's simulation
channel over a point mass) in its own process, on loopback, as the real service runs beside the
application. Two clients drive it, in alternating runs of the same length:

* **dsguide**: :class:`dsguide.devices.HaplyDevice` under :func:`dsguide.devices.run_loop` with the
  paper's VSDS, paced to 1 kHz (sleep, then spin to each deadline): one command and one state per
  tick, in lock-step on one thread.
* **asyncio** (Isaac Lab's pattern, written here for the benchmark): a ``websockets`` asyncio
  client on its own event-loop thread — receive a state, send the force the application last set,
  ``await asyncio.sleep(1 / rate)`` — with the application reading the state it stores behind a lock,
  at the same rate, from another thread. Its clients ask 200 Hz by default; here it is asked 1 kHz.

Reported per run: exchanges per second (the rate the service is driven at), the share of the 1 kHz
target, the gap between consecutive commands p50/p99/max, for dsguide the loop's tick lateness and how
long a read waited for the reply; per client the median over runs. A third run, **dsguide-unpaced**
(the same loop as fast as the exchange allows), measures the service's round trip: the headroom
over 1 kHz.

Run: ``python benchmarks/bench_haply.py [--seconds S] [--rounds R] [--rate HZ] [--quick]``; writes
``benchmarks/results/bench_haply.json`` (``DSGUIDE_BENCH_OUT`` overrides the folder). Needs websockets.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import statistics
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np

from _timing import machine_info, save

ROOT = Path(__file__).resolve().parents[1]
CLIENTS = ("dsguide", "asyncio", "dsguide-unpaced")


def start_service() -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([sys.executable, str(ROOT / "tests" / "mock_inverse_service.py")], stdin=subprocess.PIPE,
                            stdout=subprocess.PIPE, text=True)  # fmt: skip
    url = proc.stdout.readline().strip()
    if not url.startswith("ws://"):
        proc.kill()
        raise RuntimeError("the mock Inverse Service did not start")
    return proc, url


def gaps_us(stamps: list[float]) -> dict:
    g = 1e6 * np.diff(np.asarray(stamps))
    return {"gap_p50_us": float(np.percentile(g, 50)), "gap_p99_us": float(np.percentile(g, 99)), "gap_max_us": float(g.max())}


def run_dsguide(url: str, vsds, scene, rate: float, seconds: float, paced: bool = True) -> dict:
    from dsguide.devices import HaplyDevice, run_loop

    dev = HaplyDevice.for_scene(scene, url=url, rate_hz=rate, ramp_s=0.0)
    stamps: list[float] = []
    send = dev._send

    def stamped(payload):  # the time each command leaves, for the gap between commands
        send(payload)
        stamps.append(dev._sent_at)

    dev._send = stamped
    res = run_loop(vsds, dev, seconds=seconds, realtime=paced)  # the adapter's clock is the wall clock: unpaced too
    if res.error:
        raise RuntimeError(f"dsguide: {res.error}")
    t = res.timing
    wait = 1e6 * np.asarray(dev.reply_wait_s)
    span = stamps[-1] - stamps[0]
    out = {
        "client": "dsguide" if paced else "dsguide-unpaced",
        "exchanges_per_s": (len(stamps) - 1) / span,
        "reply_wait_p50_us": float(np.percentile(wait, 50)),
        "reply_wait_p99_us": float(np.percentile(wait, 99)),
        **gaps_us(stamps),
    }
    if paced:
        out.update(lateness_p50_us=1e6 * t["lateness_p50_s"], lateness_p99_us=1e6 * t["lateness_p99_s"],
                   overruns=int(t["overruns"]))  # fmt: skip
    return out


def run_asyncio(url: str, vsds, scene, rate: float, seconds: float) -> dict:
    """The background-event-loop client: state written by the loop's thread, read by the application's."""
    import websockets

    lock = threading.Lock()
    shared = {"x": None, "v": None, "force": np.zeros(3)}
    stamps: list[float] = []
    running = threading.Event()
    running.set()

    async def channel():
        async with websockets.connect(url, compression=None, ping_interval=None) as ws:
            device_id = None
            while running.is_set():
                data = json.loads(await ws.recv())
                dev = data["inverse3"][0]
                device_id = device_id or dev["device_id"]
                p, v = dev["state"]["cursor_position"], dev["state"]["cursor_velocity"]
                with lock:
                    shared["x"] = np.array([p["x"], p["z"]])
                    shared["v"] = np.array([v["x"], v["z"]])
                    f = shared["force"]
                msg = {"inverse3": [{"device_id": device_id, "commands": {"set_cursor_force": {"vector": {
                    "x": float(f[0]), "y": 0.0, "z": float(f[1])}}}}]}  # fmt: skip
                await ws.send(json.dumps(msg))
                stamps.append(time.perf_counter())
                await asyncio.sleep(1.0 / rate)
            nothing = {"set_cursor_force": {"vector": {"x": 0, "y": 0, "z": 0}}}
            zero = {"inverse3": [{"device_id": device_id, "commands": nothing}]}
            await ws.send(json.dumps(zero))

    thread = threading.Thread(target=lambda: asyncio.run(channel()), daemon=True)
    thread.start()
    while True:  # the application's loop: the controller at the rate, on the state the channel last stored
        with lock:
            x = shared["x"]
        if x is not None:
            break
        time.sleep(0.001)
    with lock:
        vsds.reset(shared["x"], 0.0)
    t0 = time.perf_counter()
    next_t = t0
    while (now := time.perf_counter()) - t0 < seconds:
        with lock:
            x, v = shared["x"], shared["v"]
        f = vsds.tick(now - t0, x, v).force
        with lock:
            shared["force"] = np.array(f, dtype=float)
        next_t += 1.0 / rate
        time.sleep(max(0.0, next_t - time.perf_counter()))
    running.clear()
    thread.join(5)
    span = stamps[-1] - stamps[0]
    return {"client": "asyncio", "exchanges_per_s": (len(stamps) - 1) / span, **gaps_us(stamps)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each run [s] (default 10)")
    ap.add_argument("--rounds", type=int, default=3, help="rounds, each running both clients (default 3)")
    ap.add_argument("--rate", type=float, default=1000.0, help="the exchange rate asked [Hz] (default 1000)")
    ap.add_argument("--quick", action="store_true", help="one round of 1 s (the smoke test)")
    args = ap.parse_args(argv)
    seconds, rounds = (1.0, 1) if args.quick else (args.seconds, args.rounds)
    try:
        import websockets  # noqa: F401
    except ImportError:
        print('bench_haply: not measured (no websockets: pip install "dsguide[haply]")')
        return 0
    from dsguide import VSDS, backend
    from dsguide.learning import learn
    from dsguide.scene import default_scene

    scene = default_scene()
    model = learn().model
    proc, url = start_service()
    runs: list[dict] = []
    try:
        for r in range(rounds):
            for client in CLIENTS if r % 2 == 0 else CLIENTS[::-1]:
                vsds = VSDS(model, scene.mapping())
                if client == "asyncio":
                    run = run_asyncio(url, vsds, scene, args.rate, seconds)
                else:
                    run = run_dsguide(url, vsds, scene, args.rate, seconds, paced=client == "dsguide")
                run.update(round=r, load_avg=os.getloadavg()[0])
                runs.append(run)
                print(f"round {r} {client:8s} {run['exchanges_per_s']:7.0f} exchanges/s  gap p50 {run['gap_p50_us']:6.0f} "
                      f"p99 {run['gap_p99_us']:6.0f} max {run['gap_max_us']:7.0f} us")  # fmt: skip
    finally:
        proc.stdin.close()
        proc.wait(10)
    summary = {}
    for client in CLIENTS:
        mine = [r for r in runs if r["client"] == client]
        keys = [k for k in mine[0] if isinstance(mine[0][k], (int, float)) and k not in ("load_avg", "round")]
        summary[client] = {k: statistics.median(r[k] for r in mine) for k in keys}
        summary[client]["share_of_target"] = summary[client]["exchanges_per_s"] / args.rate
    ratio = summary["dsguide"]["exchanges_per_s"] / summary["asyncio"]["exchanges_per_s"]
    print(f"\n{'client':16s} {'exch/s':>8s} {'of target':>9s} {'gap p99 us':>10s}")
    for client, s in summary.items():
        print(f"{client:16s} {s['exchanges_per_s']:8.0f} {100 * s['share_of_target']:8.1f} % {s['gap_p99_us']:10.0f}")
    d, u = summary["dsguide"], summary["dsguide-unpaced"]
    print(
        f"dsguide at {args.rate:g} Hz: tick lateness p50/p99 {d['lateness_p50_us']:.0f}/{d['lateness_p99_us']:.0f} us, "
        f"{d['overruns']:.0f} overruns; exchange rate {ratio:.2f}x the asyncio client's (same run)"
    )
    print(f"dsguide unpaced (the service's round trip): {u['exchanges_per_s']:.0f} exchanges/s, "
          f"a read waits p50/p99 {u['reply_wait_p50_us']:.0f}/{u['reply_wait_p99_us']:.0f} us")  # fmt: skip
    goals = {"exchanges_per_s": f">= 99.9 % of {args.rate:g}", "lateness_p99_us": f"< one period ({1e6 / args.rate:.0f} us)"}
    held = {"exchanges_per_s": d["exchanges_per_s"] >= 0.999 * args.rate,
            "lateness_p99_us": d["lateness_p99_us"] < 1e6 / args.rate}  # fmt: skip
    print(f"goals (dsguide, medians): {', '.join(f'{k} {goals[k]} ' + ('holds' if held[k] else 'MISSED') for k in goals)}")
    payload = {"machine": machine_info(), "goals": goals, "goals_held": held, "backend": backend(), "rate_hz": args.rate,
               "seconds": seconds, "rounds": rounds,
               "service": "tests/mock_inverse_service.py (own process, loopback)", "runs": runs, "summary": summary,
               "dsguide_over_asyncio_exchange_rate": ratio}  # fmt: skip
    quick = args.quick and "DSGUIDE_BENCH_OUT" not in os.environ  # a quick run never replaces the recorded result
    print(save("bench_haply" + ("_quick" if quick else ""), payload))
    return 0


if __name__ == "__main__":
    sys.exit(main())
